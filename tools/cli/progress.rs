//! Progress on stderr: a bar on a terminal, a plain line every few seconds when piped.

use std::io::IsTerminal;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A progress report of `len` units.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    len: u64,
    what: String,
    start: Instant,
    last: Mutex<Instant>,
    done: std::sync::atomic::AtomicU64,
}

impl Progress {
    /// Start one.
    pub fn new(len: u64, what: &str) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = indicatif::ProgressBar::new(len).with_message(what.to_string());
            b.set_style(
                indicatif::ProgressStyle::with_template(
                    "{msg} {bar:40} {pos}/{len} [{elapsed}<{eta}]",
                )
                .expect("valid template"),
            );
            b
        });
        Progress {
            bar,
            len,
            what: what.into(),
            start: Instant::now(),
            last: Mutex::new(Instant::now()),
            done: std::sync::atomic::AtomicU64::new(0),
        }
    }
    /// `n` more units are finished.
    pub fn inc(&self, n: u64) {
        let done = self.done.fetch_add(n, std::sync::atomic::Ordering::Relaxed) + n;
        self.set(done);
    }
    /// `done` units are finished.
    pub fn set(&self, done: u64) {
        self.done.store(done, std::sync::atomic::Ordering::Relaxed);
        match &self.bar {
            Some(b) => b.set_position(done),
            None => {
                let mut last = self.last.lock().unwrap();
                if last.elapsed() >= Duration::from_secs(10) || done == self.len {
                    *last = Instant::now();
                    eprintln!(
                        "{}: {done}/{} after {:.0} s",
                        self.what,
                        self.len,
                        self.start.elapsed().as_secs_f64()
                    );
                }
            }
        }
    }
    /// Print a line without breaking the bar.
    pub fn suspend(&self, f: impl FnOnce()) {
        match &self.bar {
            Some(b) => b.suspend(f),
            None => f(),
        }
    }
    /// Done.
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}
