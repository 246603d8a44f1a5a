//! Worker threads: a rayon pool of the size a `--threads` asks for, checked before any starts.

/// The most worker threads a `--threads` may ask for. rayon starts every worker it is given,
/// so `--threads 18446744073709551615` would otherwise spawn threads until the system refuses.
pub const MAX_THREADS: usize = 1024;

/// Runs `f` on a rayon pool of `threads` workers (1 to [`MAX_THREADS`]; `None`: the global
/// pool, one worker a core).
pub fn in_pool<T: Send>(threads: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T, String> {
    match threads {
        Some(n) if n == 0 || n > MAX_THREADS => Err(format!(
            "--threads {n}: must be 1 to {MAX_THREADS} (leave it out for one a core)"
        )),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| format!("--threads {n}: {e}"))?;
            Ok(pool.install(f))
        }
        None => Ok(f()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_pool_refuses_zero_and_absurd_thread_counts_before_spawning_any() {
        for n in [0, MAX_THREADS + 1, usize::MAX] {
            let err = in_pool(Some(n), || ()).expect_err("refused");
            assert!(err.contains(&format!("--threads {n}")), "{err}");
        }
        assert_eq!(in_pool(Some(2), rayon::current_num_threads), Ok(2));
        assert_eq!(in_pool(None, || 7), Ok(7));
    }
}
