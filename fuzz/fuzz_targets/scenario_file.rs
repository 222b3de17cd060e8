//! A scenario file: parsed and validated, or refused naming the field, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = armplan::scenario::Scenario::parse("fuzz.toml", text);
    }
});
