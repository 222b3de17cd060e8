//! The bundled scenarios: every one runs and meets its `[expect]` tables.

use armplan::plan::PlanContext;
use armplan::scenario::Scenario;
use armplan::scenario::runner;

#[test]
fn every_bundled_scenario_meets_its_expectations() {
    for s in Scenario::all_bundled().expect("bundled scenarios parse") {
        assert!(!s.expectations.is_empty(), "{} has no [expect]", s.name);
        for (planner, expectation) in &s.expectations {
            let run = runner::run(&s, *planner, PlanContext::new(0, None));
            let misses = expectation.check(&run);
            assert!(misses.is_empty(), "{} · {planner}: {misses:?}", s.name);
        }
    }
}

#[test]
fn the_scenario_files_on_disk_are_the_bundled_ones() {
    for (name, text) in armplan::scenario::BUNDLED {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("scenarios")
            .join(format!("{name}.toml"));
        let on_disk = std::fs::read_to_string(&path).expect("scenario file exists");
        assert_eq!(&on_disk, text, "{name}");
        let s = Scenario::load(&path).expect("valid");
        assert_eq!(&s.name, name, "file name and `name` agree");
    }
}
