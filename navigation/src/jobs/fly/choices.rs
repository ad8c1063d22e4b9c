//! The rows `fly` can fly: the planners, the policy's fallbacks and checks, which episodes are
//! drawn, and the planner each row flies.

use std::path::PathBuf;

use humanflow::{Gpu, HumanFlow};
use humanflow_lab::inputs::{self, load_weights};
use humanflow_lab::provenance::{self, MotionDigests};
use humanflow_lab::report::Report;

use super::{bad, FlyJob, Motion};
use crate::planners::{DcBaseline, DcPlanner, ForecastPlanner, HumanCheck, PolicyPlanner, Replan};
use crate::sim::Planner;
use crate::Result;

/// A row of the table: a planner among people, or the reference with nobody in the way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlannerKind {
    /// The DC MPC with the person standing where last seen.
    DcStatic,
    /// The DC MPC with the person moving on at constant velocity.
    DcCv,
    /// The DC MPC avoiding the person's reachable set.
    Reachable,
    /// The DC MPC on HumanFlow's forecast (one sample).
    DcForecast,
    /// The scenario MPC on HumanFlow's samples.
    Scenario,
    /// The flow-matching policy, with its safety layer when it draws more than one sequence.
    Policy,
    /// DC-static with the person lifted out of reach: the time-to-goal with nobody in the way.
    NoHuman,
}

impl PlannerKind {
    /// Every planner, in table order.
    pub const ALL: [PlannerKind; 7] = [
        PlannerKind::DcStatic,
        PlannerKind::DcCv,
        PlannerKind::Reachable,
        PlannerKind::DcForecast,
        PlannerKind::Scenario,
        PlannerKind::Policy,
        PlannerKind::NoHuman,
    ];

    /// Its name in flags, file names and records.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::DcStatic => "dc-static",
            PlannerKind::DcCv => "dc-cv",
            PlannerKind::Reachable => "reachable",
            PlannerKind::DcForecast => "dc-forecast",
            PlannerKind::Scenario => "scenario",
            PlannerKind::Policy => "policy",
            PlannerKind::NoHuman => "no-human",
        }
    }

    pub(super) fn needs_motion(self) -> bool {
        matches!(
            self,
            PlannerKind::DcForecast | PlannerKind::Scenario | PlannerKind::Policy
        )
    }
}

/// What a best-of-K policy row falls back on where no draw passes the check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fallback {
    /// A brake to hover or an escape manoeuvre.
    Escape,
    /// The DC MPC on the human the check uses, then the brake and escapes.
    Mpc,
    /// As `Mpc`, the MPC planning at every step and its plan competing with the draws on cost.
    Compete,
}

impl Fallback {
    /// Its name in flags and records.
    pub fn name(self) -> &'static str {
        match self {
            Fallback::Escape => "escape",
            Fallback::Mpc => "mpc",
            Fallback::Compete => "compete",
        }
    }
}

/// What a best-of-K policy row checks its candidates against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// The person's reachable set (sound).
    Reachable,
    /// The person's last pose moving on at constant velocity (one guess).
    Cv,
}

impl Check {
    /// Its name in flags and records.
    pub fn name(self) -> &'static str {
        match self {
            Check::Reachable => "reachable",
            Check::Cv => "cv",
        }
    }
}

/// Which episodes get a picture and an `.npz`.
#[derive(Debug, Clone, Default)]
pub struct DrawSet {
    /// Every episode.
    pub all: bool,
    /// The episodes not reaching the goal.
    pub failed: bool,
    /// The first episode flown.
    pub first: bool,
    /// These episodes (each must be among those flown).
    pub indices: Vec<usize>,
    /// The words as given, for messages.
    pub given: String,
}

impl DrawSet {
    /// Episode indices, `first`, `failed`, `all` or `none`, comma-separated.
    pub fn parse(s: &str) -> Result<Self> {
        let mut d = DrawSet {
            given: s.to_string(),
            ..Default::default()
        };
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part {
                "all" => d.all = true,
                "failed" => d.failed = true,
                "first" => d.first = true,
                "none" => {}
                n => d.indices.push(n.parse().map_err(|_| {
                    bad(format!(
                        "--draw {s:?}: {n:?} is not an episode index, first, failed, all or none"
                    ))
                })?),
            }
        }
        Ok(d)
    }

    /// Every index asked for is an episode flown (`episodes`: their indices, in order).
    pub(super) fn check(&self, episodes: &[usize]) -> Result<()> {
        match self.indices.iter().find(|i| !episodes.contains(i)) {
            Some(i) => Err(bad(format!(
                "--draw {:?}: episode {i} is not among the {} episodes flown ({})",
                self.given,
                episodes.len(),
                list_indices(episodes)
            ))),
            None => Ok(()),
        }
    }

    /// Whether episode `index` (failed or not) is to be drawn; `first` is the first flown.
    pub(super) fn wants(&self, index: usize, first: usize, failed: bool) -> bool {
        self.all
            || self.indices.contains(&index)
            || (self.first && index == first)
            || (self.failed && failed)
    }
}

/// Episode indices for a message: all of them, or the first and last few.
fn list_indices(indices: &[usize]) -> String {
    let show = |v: &[usize]| {
        v.iter()
            .map(|i| i.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    };
    if indices.len() <= 12 {
        show(indices)
    } else {
        format!(
            "{}, …, {}",
            show(&indices[..6]),
            show(&indices[indices.len() - 3..])
        )
    }
}

/// One row to fly: label, planner, policy file, draws, fallback, check.
pub(super) struct Row<'a> {
    pub(super) label: String,
    pub(super) kind: PlannerKind,
    pub(super) policy: Option<&'a PathBuf>,
    pub(super) draws: usize,
    pub(super) fallback: Fallback,
    pub(super) check: HumanCheck,
    pub(super) replan: Replan,
}

impl FlyJob {
    /// One row per planner, and per policy file, draw count, fallback and check for `policy`.
    pub(super) fn rows(&self) -> Vec<Row<'_>> {
        let mut rows = Vec::new();
        for &kind in &self.planners {
            if kind != PlannerKind::Policy {
                rows.push(Row {
                    label: kind.name().into(),
                    kind,
                    policy: None,
                    draws: 1,
                    fallback: Fallback::Escape,
                    check: HumanCheck::Reachable,
                    replan: Replan::Every,
                });
                continue;
            }
            for (i, f) in self.policy.iter().enumerate() {
                let base = if i == 0 {
                    "policy".to_string()
                } else {
                    format!("policy{}", i + 1)
                };
                for &k in &self.policy_samples {
                    if k == 1 {
                        for &replan in &self.policy_replan {
                            rows.push(Row {
                                label: match replan {
                                    Replan::Every => base.clone(),
                                    r => format!("{base}-{}", r.name()),
                                },
                                kind,
                                policy: Some(f),
                                draws: 1,
                                fallback: Fallback::Escape,
                                check: HumanCheck::Reachable,
                                replan,
                            });
                        }
                        continue;
                    }
                    for &fallback in &self.policy_fallback {
                        let mut label = format!("{base}-best{k}");
                        if fallback != Fallback::Escape {
                            label += &format!("-{}", fallback.name());
                        }
                        for &c in &self.policy_check {
                            let (label, check) = match c {
                                Check::Cv => (format!("{label}-cv"), HumanCheck::ConstantVelocity),
                                Check::Reachable => (label.clone(), HumanCheck::Reachable),
                            };
                            rows.push(Row {
                                label,
                                kind,
                                policy: Some(f),
                                draws: k,
                                fallback,
                                check,
                                replan: Replan::Every,
                            });
                        }
                    }
                }
            }
        }
        rows
    }

    /// The planner of a row.
    pub(super) fn planner(
        &self,
        row: &Row,
        motion: Option<&Motion>,
        digests: Option<&MotionDigests>,
        report: &dyn Report,
    ) -> Result<Box<dyn Planner>> {
        let dc = |b| -> Box<dyn Planner> { Box::new(DcPlanner::new(b)) };
        let motion = || motion.ok_or_else(|| bad("the motion weights are read for model rows"));
        let forecast = |samples: usize| -> Result<Box<dyn Planner>> {
            let m = motion()?;
            Ok(Box::new(ForecastPlanner::new(
                inputs::model_method(&m.weights, samples, self.seed)?,
                m.mean,
            )))
        };
        Ok(match row.kind {
            PlannerKind::DcStatic | PlannerKind::NoHuman => dc(DcBaseline::Static),
            PlannerKind::DcCv => dc(DcBaseline::ConstantVelocity),
            PlannerKind::Reachable => dc(DcBaseline::Reachable),
            PlannerKind::DcForecast => forecast(1)?,
            PlannerKind::Scenario => forecast(self.samples)?,
            PlannerKind::Policy => {
                let m = motion()?;
                let file = row.policy.ok_or_else(|| bad("a policy row has its file"))?;
                let digests = digests
                    .ok_or_else(|| bad("the motion weights are digested for policy rows"))?;
                let gpu = Gpu::new()?;
                let motion_model = HumanFlow::load(&gpu, &m.weights)?;
                let policy_weights = load_weights(file, report)?;
                provenance::check_policy_motion_record(&policy_weights, file, digests, report)
                    .map_err(bad)?;
                let policy = HumanFlow::load(&gpu, &policy_weights)
                    .map_err(|e| bad(format!("--policy {}: {e}", file.display())))?;
                let planner = if row.draws == 1 {
                    PolicyPlanner::alone(
                        gpu,
                        &motion_model,
                        &policy,
                        m.mean,
                        self.seed,
                        row.replan,
                    )?
                } else {
                    PolicyPlanner::best_of(
                        gpu,
                        &motion_model,
                        &policy,
                        m.mean,
                        self.seed,
                        row.draws,
                    )?
                }
                .with_check(row.check);
                Box::new(match row.fallback {
                    Fallback::Mpc => planner.with_mpc_fallback(),
                    Fallback::Compete => planner.with_competing_mpc(),
                    Fallback::Escape => planner,
                })
            }
        })
    }
}
