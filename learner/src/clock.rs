//! Wall-clock time since the Unix epoch, the one place the learner reads it (run and
//! incarnation ids, publication times, TensorBoard wall times).

/// Now, microseconds since the Unix epoch (0 if the clock is before it).
pub fn unix_micros() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64)
}

/// Now, seconds since the Unix epoch.
pub fn unix_secs() -> f64 {
    unix_micros() as f64 / 1e6
}
