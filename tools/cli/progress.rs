//! The command line's [`Report`]: a bar per stage on a terminal, plain lines when piped (the
//! lab's [`Lines`]); notes on stderr, above any bar.

use std::io::IsTerminal;

use humanflow_lab::report::{Lines, Report, Stage};

/// Bars on a terminal, else lines.
pub struct Bars {
    terminal: bool,
}

impl Bars {
    /// For stderr as it is.
    pub fn new() -> Self {
        Bars {
            terminal: std::io::stderr().is_terminal(),
        }
    }
}

struct Bar(indicatif::ProgressBar);

impl Stage for Bar {
    fn set(&self, done: u64) {
        self.0.set_position(done);
    }
    fn inc(&self, n: u64) {
        self.0.inc(n);
    }
    fn say(&self, line: &str) {
        self.0.suspend(|| eprintln!("{line}"));
    }
}

impl Drop for Bar {
    fn drop(&mut self) {
        self.0.finish_and_clear();
    }
}

impl Report for Bars {
    fn stage(&self, what: &str, len: u64) -> Box<dyn Stage + '_> {
        if !self.terminal {
            return Lines.stage(what, len);
        }
        let b = indicatif::ProgressBar::new(len).with_message(what.to_string());
        let style =
            indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len} [{elapsed}<{eta}]")
                .expect("a valid template");
        b.set_style(style);
        Box::new(Bar(b))
    }
    fn say(&self, line: &str) {
        eprintln!("{line}");
    }
}
