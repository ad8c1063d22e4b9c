//! The follow sweep of `eval --follow-prior A,B,…`: rows of the model that differ only in how
//! they follow the observation, from one run of the model per window (how a weights file's
//! `motion.follow` is chosen on validation).

use crate::eval::{Method, WindowInput};
use humanflow::motion::window::Frame;

/// Rows of one model that differ only in how they follow the observation (`eval --follow-prior
/// A,B,…`): the model runs once per window, in the first row, and every row applies its own
/// following to that run's samples. The evaluation calls a window's methods in order, so the
/// rows after the first read the first's run; each checks that it is the same window.
pub struct FollowRow {
    shared: std::rc::Rc<std::cell::RefCell<FollowSweep>>,
    index: usize,
}

struct FollowSweep {
    method: humanflow::tracking::TrackingMethod,
    follows: Vec<humanflow::motion::follow::Follow>,
    /// The window's key and each row's samples.
    last: Option<(u64, Vec<Vec<Vec<Frame>>>)>,
}

/// One [`FollowRow`] per following of `follows`, over `method` (its own following is not used).
pub fn follow_rows(
    method: humanflow::tracking::TrackingMethod,
    follows: &[humanflow::motion::follow::Follow],
) -> Vec<FollowRow> {
    let shared = std::rc::Rc::new(std::cell::RefCell::new(FollowSweep {
        method,
        follows: follows.to_vec(),
        last: None,
    }));
    (0..follows.len())
        .map(|index| FollowRow {
            shared: shared.clone(),
            index,
        })
        .collect()
}

/// A window's identity for [`FollowRow`]: a hash of what the model reads.
fn window_key(w: &WindowInput) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    let mut eat = |v: u64| {
        h ^= v;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    };
    for (f, vis) in w.observation.joints.iter().zip(&w.observation.visible) {
        for (p, &v) in f.iter().zip(vis) {
            p.iter().for_each(|c| eat(c.to_bits()));
            eat(v as u64);
        }
    }
    eat(w.t_obs as u64);
    if let Some(s) = w.scene {
        eat(s.points.len() as u64);
        s.sensor.iter().for_each(|c| eat(c.to_bits()));
    }
    h
}

impl Method for FollowRow {
    fn name(&self) -> String {
        let s = self.shared.borrow();
        let f = s.follows[self.index];
        let how = if f.is_off() {
            "not following the observation".to_string()
        } else {
            format!("following σm {} m, σ {} frames", f.prior, f.sigma)
        };
        format!(
            "HumanFlow (engine, {} samples{}, {how})",
            s.method.samples(),
            if s.method.uses_scene() {
                ""
            } else {
                ", scene unknown"
            },
        )
    }

    fn predict(&mut self, w: &WindowInput) -> crate::Result<Vec<Vec<Frame>>> {
        let key = window_key(w);
        let mut s = self.shared.borrow_mut();
        if self.index == 0 {
            let scan = w.scene.map(|sc| (sc.sensor, sc.points.as_slice()));
            let follows = s.follows.clone();
            let out = s.method.forecast_each(w.observation, scan, &follows)?;
            s.last = Some((key, out));
        }
        match &s.last {
            Some((k, out)) if *k == key => Ok(out[self.index].clone()),
            _ => Err(crate::Error::Input {
                call: "FollowRow::predict".into(),
                problem: format!(
                    "row {} of a follow sweep was called before row 0 on this window: the rows must run in order on each window",
                    self.index
                ),
            }),
        }
    }
}
