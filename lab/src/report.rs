//! What a long job tells its user while it runs: the stages it goes through with their
//! progress, and notes (a frame rate it assumed, a clip it left out). The jobs of this crate
//! and of `humanflow-navigation` take a [`Report`]; the command-line tool draws bars on a
//! terminal, [`Lines`] writes a plain line every few seconds to stderr, and [`Quiet`] says
//! nothing (everything a job assumed is also in its result).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Where a job reports its stages and notes.
pub trait Report: Sync {
    /// A stage of `len` steps called `what` begins; it ends when the returned value drops.
    fn stage(&self, what: &str, len: u64) -> Box<dyn Stage + '_>;
    /// A line for the user, as it is (the job writes its own `note: `, `left out: ` …).
    fn say(&self, line: &str);
}

/// One stage's progress.
pub trait Stage: Sync {
    /// `done` steps are finished.
    fn set(&self, done: u64);
    /// `n` more steps are finished.
    fn inc(&self, n: u64);
    /// A line for the user while the stage runs.
    fn say(&self, line: &str);
}

/// Says nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct Quiet;

struct QuietStage;

impl Stage for QuietStage {
    fn set(&self, _: u64) {}
    fn inc(&self, _: u64) {}
    fn say(&self, _: &str) {}
}

impl Report for Quiet {
    fn stage(&self, _: &str, _: u64) -> Box<dyn Stage + '_> {
        Box::new(QuietStage)
    }
    fn say(&self, _: &str) {}
}

/// Plain lines on stderr: notes as they come, and each stage's count every 10 seconds and at
/// its end (`what: done/len after N s`), for logs and pipes.
#[derive(Debug, Default, Clone, Copy)]
pub struct Lines;

/// A [`Lines`] stage.
struct LineStage {
    what: String,
    len: u64,
    start: Instant,
    last: Mutex<Instant>,
    done: AtomicU64,
}

impl Stage for LineStage {
    fn set(&self, done: u64) {
        self.done.store(done, Ordering::Relaxed);
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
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
    fn inc(&self, n: u64) {
        let done = self.done.fetch_add(n, Ordering::Relaxed) + n;
        self.set(done);
    }
    fn say(&self, line: &str) {
        eprintln!("{line}");
    }
}

impl Report for Lines {
    fn stage(&self, what: &str, len: u64) -> Box<dyn Stage + '_> {
        Box::new(LineStage {
            what: what.to_string(),
            len,
            start: Instant::now(),
            last: Mutex::new(Instant::now()),
            done: AtomicU64::new(0),
        })
    }
    fn say(&self, line: &str) {
        eprintln!("{line}");
    }
}
