//! Progress of the long commands (`study ...`, `bench`), on stderr only (stdout carries the
//! tables): on a terminal, one bar redrawn in place, `[#########---------] 3/12 graphs 4.1 s
//! <what just finished>`; otherwise (a pipe, a log file, CI) one count line per finished item,
//! `3/12 graphs: <what just finished>`. Safe to call from the threads of a parallel study.

use std::io::{IsTerminal, Write};
use std::sync::Mutex;
use std::time::Instant;

/// Characters of the bar between its brackets.
const BAR_WIDTH: usize = 24;

/// The progress of `total` items of one kind (`unit`: "graphs", "runs", "trials").
pub struct Progress {
    total: usize,
    unit: &'static str,
    bar: bool,
    start: Instant,
    done: Mutex<usize>,
}

impl Progress {
    /// A bar when stderr is a terminal, count lines otherwise.
    pub fn new(total: usize, unit: &'static str) -> Self {
        Self::with_bar(total, unit, std::io::stderr().is_terminal())
    }

    /// A bar (`bar`) or count lines, whatever stderr is.
    pub fn with_bar(total: usize, unit: &'static str, bar: bool) -> Self {
        Progress { total, unit, bar, start: Instant::now(), done: Mutex::new(0) }
    }

    /// Counts one finished item, described by `detail` (may be empty), and shows the count.
    pub fn finish_one(&self, detail: &str) {
        let mut done = self.done.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        *done += 1;
        let text = self.render(*done, detail, self.start.elapsed().as_secs_f64(), terminal_columns());
        // Written under the lock, in one call, so that lines of parallel items do not interleave.
        let mut err = std::io::stderr().lock();
        let _ = err.write_all(text.as_bytes());
        let _ = err.flush();
    }

    /// What [`Self::finish_one`] writes once `done` items are finished after `seconds`: the bar
    /// (starting with a carriage return and an erase-line, ending with a newline after the last
    /// item; the detail cut to fit in `columns`) or a count line.
    fn render(&self, done: usize, detail: &str, seconds: f64, columns: usize) -> String {
        let (total, unit) = (self.total, self.unit);
        if !self.bar {
            return if detail.is_empty() {
                format!("{done}/{total} {unit}\n")
            } else {
                format!("{done}/{total} {unit}: {detail}\n")
            };
        }
        let filled = (BAR_WIDTH * done).checked_div(total).unwrap_or(BAR_WIDTH).min(BAR_WIDTH);
        let mut line = format!("[{}{}] {done}/{total} {unit} {seconds:.1} s", "#".repeat(filled), "-".repeat(BAR_WIDTH - filled));
        let room = columns.saturating_sub(line.chars().count() + 3);
        if !detail.is_empty() && room > 0 {
            line.push_str("  ");
            line.extend(detail.chars().take(room));
        }
        let end = if done >= total { "\n" } else { "" };
        format!("\r\x1b[2K{line}{end}")
    }
}

/// The width of the terminal on stderr (80 when unknown).
fn terminal_columns() -> usize {
    #[cfg(unix)]
    {
        // SAFETY: TIOCGWINSZ writes a winsize into the struct we pass, nothing else.
        let mut size: libc::winsize = unsafe { std::mem::zeroed() };
        if unsafe { libc::ioctl(libc::STDERR_FILENO, libc::TIOCGWINSZ, &mut size) } == 0 && size.ws_col > 0 {
            return size.ws_col as usize;
        }
    }
    std::env::var("COLUMNS").ok().and_then(|c| c.parse().ok()).unwrap_or(80)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_lines_off_a_terminal() {
        let p = Progress::with_bar(12, "graphs", false);
        assert_eq!(p.render(3, "", 1.0, 80), "3/12 graphs\n");
        assert_eq!(p.render(12, "rmse 0.05 trial 2", 1.0, 80), "12/12 graphs: rmse 0.05 trial 2\n");
    }

    #[test]
    fn a_bar_on_a_terminal() {
        let p = Progress::with_bar(4, "runs", true);
        let half = p.render(2, "intel run 2", 3.25, 200);
        assert_eq!(half, format!("\r\x1b[2K[{}{}] 2/4 runs 3.2 s  intel run 2", "#".repeat(12), "-".repeat(12)));
        // The last one ends the line; a narrow terminal cuts the detail.
        let last = p.render(4, "a long description of the item", 9.0, 50);
        assert!(last.ends_with('\n') && last.contains(&format!("[{}] 4/4 runs 9.0 s", "#".repeat(24))));
        assert!(last.trim_end().chars().count() <= 50 + 4, "{last:?}");
        // No items: a full bar, no division by zero.
        assert!(Progress::with_bar(0, "graphs", true).render(0, "", 0.0, 80).contains(&"#".repeat(24)));
    }
}
