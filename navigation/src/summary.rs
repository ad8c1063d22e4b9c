//! The rows of the paper's Tables III and IV from flown episodes: [`Summary`] (collision-free
//! and goal shares, distances, times, planning cost) and [`PairedTime`] (time-to-goal against a
//! reference planner on the episodes both reached, with a bootstrap interval).

use super::sim::{percentile, Episode, Outcome};

/// The outcomes of a set of episodes, as a row of Table III (and IV).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Summary {
    /// The planner.
    pub planner: String,
    /// Episodes flown.
    pub episodes: usize,
    /// Episodes without a collision (with the human or the scene), percent.
    pub collision_free_percent: f64,
    /// Episodes that ended in a collision with the human.
    pub human_collisions: usize,
    /// Episodes that ended in a collision with the scene.
    pub scene_collisions: usize,
    /// Episodes that reached the goal, percent.
    pub goal_percent: f64,
    /// Episodes that timed out.
    pub timeouts: usize,
    /// Steps at which the planner failed (a fallback control was flown), over all episodes.
    pub planner_failures: usize,
    /// Episodes with at least one planner failure.
    pub episodes_with_failures: usize,
    /// Steps whose command was saturated at the vehicle's limits, over all episodes.
    pub saturated_steps: usize,
    /// Steps that flew a safety layer's fallback, over all episodes.
    pub fallback_steps: usize,
    /// Steps that flew a safety layer's unverified controls, over all episodes.
    pub unverified_steps: usize,
    /// Steps flown, over all episodes.
    pub steps: usize,
    /// Smallest MAV–body distance per episode: 5th and 50th percentile, metres.
    pub min_distance: [Option<f64>; 2],
    /// Time to goal percentiles 25/50/75 over the episodes that reached it, seconds.
    pub time_to_goal: [Option<f64>; 3],
    /// Planning time per step over all steps: median and 99th percentile, milliseconds.
    pub planning_ms: [Option<f64>; 2],
}

impl Summary {
    /// Aggregate `episodes` flown by `planner`.
    pub fn of(planner: &str, episodes: &[Episode]) -> Self {
        let n = episodes.len();
        let count = |o: Outcome| episodes.iter().filter(|e| e.outcome == o).count();
        let pct = |k: usize| 100.0 * k as f64 / n.max(1) as f64;
        let sorted = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v
        };
        let ttg = sorted(episodes.iter().filter_map(|e| e.time_to_goal).collect());
        let dmin = sorted(episodes.iter().map(|e| e.min_distance).collect());
        let plan = sorted(
            episodes
                .iter()
                .flat_map(|e| e.planning_seconds.iter().map(|s| 1e3 * s))
                .collect(),
        );
        let collisions = episodes.iter().filter(|e| e.outcome.is_collision()).count();
        Summary {
            planner: planner.into(),
            episodes: n,
            collision_free_percent: pct(n - collisions),
            human_collisions: count(Outcome::HumanCollision),
            scene_collisions: count(Outcome::SceneCollision),
            goal_percent: pct(count(Outcome::GoalReached)),
            timeouts: count(Outcome::TimedOut),
            planner_failures: episodes.iter().map(|e| e.planner_failures.len()).sum(),
            episodes_with_failures: episodes
                .iter()
                .filter(|e| !e.planner_failures.is_empty())
                .count(),
            saturated_steps: episodes.iter().map(|e| e.saturated_steps).sum(),
            fallback_steps: episodes.iter().map(|e| e.fallback_steps).sum(),
            unverified_steps: episodes.iter().map(|e| e.unverified_steps).sum(),
            steps: episodes.iter().map(|e| e.planning_seconds.len()).sum(),
            min_distance: [5.0, 50.0].map(|q| percentile(&dmin, q)),
            time_to_goal: [25.0, 50.0, 75.0].map(|q| percentile(&ttg, q)),
            planning_ms: [50.0, 99.0].map(|q| percentile(&plan, q)),
        }
    }

    /// The Markdown table of `rows` (one per planner, the same episodes).
    pub fn table(rows: &[Summary]) -> String {
        let f2 = |v: Option<f64>| v.map_or("–".into(), |x| format!("{x:.2}"));
        let mut s = String::from(
            "| Planner | episodes | collision-free | goal | timeouts | collisions human / scene | planner failures (steps / episodes) | commands saturated (steps) | fallback flown (steps) | unverified (steps) | min distance p5 / p50 (m) | time-to-goal p25 / p50 / p75 (s) | planning ms/step p50 / p99 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in rows {
            s += &format!(
                "| {} | {} | {:.0} % | {:.0} % | {} | {} / {} | {} / {} | {} of {} | {} | {} | {} / {} | {} / {} / {} | {} / {} |\n",
                r.planner,
                r.episodes,
                r.collision_free_percent,
                r.goal_percent,
                r.timeouts,
                r.human_collisions,
                r.scene_collisions,
                r.planner_failures,
                r.episodes_with_failures,
                r.saturated_steps,
                r.steps,
                r.fallback_steps,
                r.unverified_steps,
                f2(r.min_distance[0]),
                f2(r.min_distance[1]),
                f2(r.time_to_goal[0]),
                f2(r.time_to_goal[1]),
                f2(r.time_to_goal[2]),
                f2(r.planning_ms[0]),
                f2(r.planning_ms[1]),
            );
        }
        s
    }
}

/// One planner's time-to-goal against a reference planner's on the episodes both reached the
/// goal in: the paired comparison that a "faster than" claim needs, since the medians of two
/// [`Summary`] rows are taken over different episodes.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PairedTime {
    /// The planner compared.
    pub planner: String,
    /// The planner it is compared with.
    pub reference: String,
    /// Episodes that both reached the goal in.
    pub pairs: usize,
    /// Mean of the planner's time-to-goal minus the reference's over the pairs, seconds
    /// (negative: the planner is faster). None without pairs.
    pub mean_difference: Option<f64>,
    /// Median of those differences, seconds. None without pairs.
    pub median_difference: Option<f64>,
    /// A 95 % bootstrap interval of that mean (percentiles of [`PAIRED_RESAMPLES`] resamples
    /// of the pairs, from a fixed seed), seconds. None with fewer than 2 pairs.
    pub ci95: Option<[f64; 2]>,
    /// Pairs in which the planner was faster.
    pub faster: usize,
    /// Pairs in which it was slower.
    pub slower: usize,
}

/// Bootstrap resamples behind [`PairedTime::ci95`].
pub const PAIRED_RESAMPLES: usize = 4000;

impl PairedTime {
    /// Compare `planner`'s episodes with `reference`'s (name and episodes each), flown on the
    /// same setups in the same order. An error where the two hold different numbers of
    /// episodes.
    pub fn of(reference: (&str, &[Episode]), planner: (&str, &[Episode])) -> crate::Result<Self> {
        if reference.1.len() != planner.1.len() {
            return Err(crate::Error::Input {
                call: "PairedTime::of".into(),
                problem: format!(
                    "{} flew {} episodes and {} flew {}: a paired comparison needs the same episodes",
                    reference.0,
                    reference.1.len(),
                    planner.0,
                    planner.1.len()
                ),
            });
        }
        let d: Vec<f64> = reference
            .1
            .iter()
            .zip(planner.1)
            .filter_map(|(r, p)| Some(p.time_to_goal? - r.time_to_goal?))
            .collect();
        let n = d.len();
        let ci95 = (n > 1).then(|| {
            let mut rng = humanflow::rng::Rng::new(0x7061_6972);
            let mut means: Vec<f64> = (0..PAIRED_RESAMPLES)
                .map(|_| {
                    (0..n)
                        .map(|_| d[(rng.next_u64() % n as u64) as usize])
                        .sum::<f64>()
                        / n as f64
                })
                .collect();
            means.sort_by(f64::total_cmp);
            [2.5, 97.5].map(|q| percentile(&means, q).unwrap_or(f64::NAN))
        });
        Ok(PairedTime {
            planner: planner.0.into(),
            reference: reference.0.into(),
            pairs: n,
            mean_difference: (n > 0).then(|| d.iter().sum::<f64>() / n as f64),
            median_difference: {
                let mut sorted = d.clone();
                sorted.sort_by(f64::total_cmp);
                percentile(&sorted, 50.0)
            },
            ci95,
            faster: d.iter().filter(|&&x| x < 0.0).count(),
            slower: d.iter().filter(|&&x| x > 0.0).count(),
        })
    }

    /// The Markdown table of `rows`.
    pub fn table(rows: &[PairedTime]) -> String {
        let s2 = |v: f64| format!("{v:+.3}");
        let mut s = String::from(
            "| Planner | against | episodes both reached the goal in | time-to-goal difference, mean (s) | 95 % bootstrap interval of the mean (s) | median difference (s) | faster / slower in |\n|---|---|---|---|---|---|---|\n",
        );
        for r in rows {
            s += &format!(
                "| {} | {} | {} | {} | {} | {} | {} / {} |\n",
                r.planner,
                r.reference,
                r.pairs,
                r.mean_difference.map_or("–".into(), s2),
                r.ci95
                    .map_or("–".into(), |[a, b]| format!("{} … {}", s2(a), s2(b))),
                r.median_difference.map_or("–".into(), s2),
                r.faster,
                r.slower,
            );
        }
        s
    }
}
