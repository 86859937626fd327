//! Log lines above the progress bar: while a bar is drawn, every log line the tracing
//! subscriber writes goes out through indicatif's `ProgressBar::suspend`, which clears the
//! bar, writes the line and draws the bar again below it, so the bar stays at the bottom of
//! the terminal instead of being scrolled away.

use indicatif::ProgressBar;
use std::io::{self, Write};
use std::sync::Mutex;

/// The bar log lines are written above, while one is shown.
static BAR: Mutex<Option<ProgressBar>> = Mutex::new(None);

/// The subscriber's writer (`tracing_subscriber::fmt().with_writer(LogWriter::default)`):
/// stderr, above the bar while [`logs_above`] holds one.
#[derive(Debug, Default)]
pub struct LogWriter;

impl Write for LogWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        // The subscriber formats each event into one buffer and writes it whole.
        let bar = BAR.lock().ok().and_then(|bar| bar.clone());
        match bar {
            Some(bar) => bar.suspend(|| io::stderr().write_all(buf))?,
            None => io::stderr().write_all(buf)?,
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        io::stderr().flush()
    }
}

/// Log lines go above `bar` until the guard drops.
pub fn logs_above(bar: &ProgressBar) -> BarGuard {
    if let Ok(mut slot) = BAR.lock() {
        *slot = Some(bar.clone());
    }
    BarGuard
}

/// Returned by [`logs_above`]; log lines go straight to stderr again once it drops.
#[derive(Debug)]
pub struct BarGuard;

impl Drop for BarGuard {
    fn drop(&mut self) {
        if let Ok(mut slot) = BAR.lock() {
            *slot = None;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_guard_holds_the_bar_only_while_it_lives() -> io::Result<()> {
        let bar = ProgressBar::hidden();
        {
            let _guard = logs_above(&bar);
            assert!(BAR.lock().expect("lock").is_some());
            // Through the bar: a hidden bar's suspend runs the write.
            assert_eq!(LogWriter.write(b"")?, 0);
        }
        assert!(BAR.lock().expect("lock").is_none());
        Ok(())
    }
}
