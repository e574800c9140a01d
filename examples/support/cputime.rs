//! CPU time of the running process, for the examples that measure (shared by
//! `#[path]` inclusion).

/// Seconds of CPU time used by this process so far (user + system, from `/proc/self/stat`;
/// 0 where unavailable): robust against other jobs on the machine for a one-thread run.
pub fn cpu_seconds() -> f64 {
    std::fs::read_to_string("/proc/self/stat")
        .ok()
        .and_then(|s| {
            let f: Vec<String> = s
                .rsplit(')')
                .next()?
                .split_whitespace()
                .map(String::from)
                .collect();
            let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
            Some(ticks / 100.0)
        })
        .unwrap_or(0.0)
}
