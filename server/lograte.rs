//! Rate-limited logging of what peers on the network keep doing (bad frames, wrong tokens,
//! replies a client does not read): a flood writes a line with a count, not a line per
//! frame. What peers send is logged with `?` (Debug), which escapes control characters,
//! so a newline in a robot's message cannot forge log lines.

use std::time::{Duration, Instant};

/// A rate limit for a log line about what a peer keeps doing: the first time, then at most
/// once per period, with how many times it happened since the last line.
pub struct LogEvery {
    period: Duration,
    last: Option<Instant>,
    count: u64,
}

impl LogEvery {
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            last: None,
            count: 0,
        }
    }

    /// It happened again at `now`: `Some(times since the last line)` when a line is due.
    pub fn note(&mut self, now: Instant) -> Option<u64> {
        self.count += 1;
        if self
            .last
            .is_none_or(|at| now.duration_since(at) >= self.period)
        {
            self.last = Some(now);
            Some(std::mem::take(&mut self.count))
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeated_log_line_is_written_once_per_period_with_its_count() {
        let mut l = LogEvery::new(Duration::from_secs(10));
        let t0 = Instant::now();
        // 200,000 bad frames in 20 s: the first, then one line per 10 s carrying the count.
        let lines: Vec<u64> = (0..=200_000u64)
            .filter_map(|k| l.note(t0 + Duration::from_micros(k * 100)))
            .collect();
        assert_eq!(lines, vec![1, 100_000, 100_000]);
    }
}
