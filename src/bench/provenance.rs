//! Where and when a measurement was made: the date (UTC), the commit the binary was built
//! from, the host's CPU and core count, and the command line. `armplan bench` heads every
//! Markdown and JSON report with it, so a file written with `--out` under
//! `docs/measurements/` says what it measured and where, and a figure never outlives its
//! context in prose.

use serde::Serialize;

/// The provenance of one measurement.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Provenance {
    /// `YYYY-MM-DD HH:MM UTC`.
    pub date_utc: String,
    /// The commit the binary was built from (`+changes` when the tree had uncommitted changes).
    pub commit: String,
    /// The CPU model and the number of logical CPUs the process may use.
    pub host: String,
    /// The command line, arguments joined by spaces.
    pub command: String,
}

impl Provenance {
    /// This process, now.
    pub fn here(command: impl Into<String>) -> Provenance {
        let secs = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let cpus = std::thread::available_parallelism().map_or(1, usize::from);
        let model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| cpu_model(&t))
            .unwrap_or_else(|| std::env::consts::ARCH.to_owned());
        Provenance {
            date_utc: utc_minute(secs),
            commit: env!("ARMPLAN_COMMIT").to_owned(),
            host: format!("{model}, {cpus} CPUs, {}", std::env::consts::OS),
            command: command.into(),
        }
    }

    /// The Markdown lines that head a report.
    pub fn markdown(&self) -> String {
        format!(
            "Measured {} at commit `{}` on {}.\nCommand: `{}`\n",
            self.date_utc, self.commit, self.host, self.command
        )
    }
}

/// The first `model name` of a `/proc/cpuinfo` text.
fn cpu_model(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.split_whitespace().collect::<Vec<_>>().join(" "))
        .filter(|v| !v.is_empty())
}

/// `secs` since the Unix epoch as `YYYY-MM-DD HH:MM UTC` (the proleptic Gregorian calendar,
/// by the days-from-civil inversion of H. Hinnant's `civil_from_days`).
fn utc_minute(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1_460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        rem / 3_600,
        rem % 3_600 / 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_the_civil_calendar_in_utc() {
        assert_eq!(utc_minute(0), "1970-01-01 00:00 UTC");
        // 2000-02-29 12:34 UTC: a leap day of a century leap year.
        assert_eq!(utc_minute(951_827_640), "2000-02-29 12:34 UTC");
        // 2026-12-22 07:55 UTC.
        assert_eq!(utc_minute(1_797_926_100), "2026-12-22 07:55 UTC");
        // 2100-03-01 00:00 UTC: 2100 is no leap year.
        assert_eq!(utc_minute(4_107_542_400), "2100-03-01 00:00 UTC");
    }

    #[test]
    fn the_cpu_model_is_read_from_cpuinfo() {
        let text = "processor\t: 0\nmodel name\t: Some  CPU @ 2.0GHz\nflags\t: x\n";
        assert_eq!(cpu_model(text).as_deref(), Some("Some CPU @ 2.0GHz"));
        assert_eq!(cpu_model("processor\t: 0\n"), None);
    }
}
