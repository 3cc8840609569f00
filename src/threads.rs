//! Thread and job counts as the machine can run them: a count asked for beyond
//! [`std::thread::available_parallelism`] is capped at it, with one warning on stderr (a
//! `--threads 100000` once started a hundred thousand threads and drove a 2-core machine's load
//! past 300).

/// The threads (or jobs) this machine can run at once; 1 when that cannot be told.
pub fn available() -> usize {
    std::thread::available_parallelism().map_or(1, usize::from)
}

/// `requested` capped at `available`: the count and, when it was capped, the warning to show
/// (`what` names the option, e.g. `--threads`). 0 ("all cores") stays 0.
pub fn cap_at(requested: usize, available: usize, what: &str) -> (usize, Option<String>) {
    let available = available.max(1);
    if requested <= available {
        return (requested, None);
    }
    (
        available,
        Some(format!(
            "warning: {what} {requested} is more than the {available} this machine can run at once; using {available}"
        )),
    )
}

/// `requested` capped at what this machine can run ([`available`]); a capped count is warned
/// on stderr, one line.
pub fn capped(requested: usize, what: &str) -> usize {
    let (n, warning) = cap_at(requested, available(), what);
    if let Some(w) = warning {
        eprintln!("{w}");
    }
    n
}

#[cfg(test)]
mod tests {
    use super::cap_at;

    #[test]
    fn counts_beyond_the_machine_are_capped_and_warned() {
        assert_eq!(cap_at(0, 2, "--threads"), (0, None));
        assert_eq!(cap_at(2, 2, "--threads"), (2, None));
        let (n, w) = cap_at(100_000, 2, "--threads");
        assert_eq!(n, 2);
        let w = w.unwrap_or_default();
        assert!(
            w.contains("--threads 100000") && w.contains("using 2"),
            "{w}"
        );
        assert_eq!(cap_at(3, 0, "--jobs").0, 1);
    }
}
