//! The wall clock, read for the binaries (feature `io`; the library takes time passed in).

use crate::link::first_seq_at;

/// [`first_seq_at`] now.
pub fn first_seq_now() -> u64 {
    let unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    first_seq_at(unix_s)
}

#[cfg(test)]
mod tests {
    #[test]
    fn first_seq_now_is_the_microsecond_clock() {
        assert!(super::first_seq_now() > 1_700_000_000_000_000);
    }
}
