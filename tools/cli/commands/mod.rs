//! One file per command: its flags, the job they make, and what it prints.

pub mod convert;
pub mod eval;
pub mod fly;
pub mod info;
pub mod policy_data;
pub mod render;
pub mod split;
pub mod track;
pub mod train_data;
pub mod verify;

/// `occ-l`, `occ-10` or `forecast`: the protocols of `eval` and `render`.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ProtocolArg {
    /// The lower body hidden in every frame.
    #[value(name = "occ-l")]
    OccL,
    /// 10 % of the frames hidden.
    #[value(name = "occ-10")]
    Occ10,
    /// The first --observed frames seen, the rest forecast.
    Forecast,
}

impl ProtocolArg {
    /// The lab's name of it.
    pub fn name(self) -> String {
        use clap::ValueEnum;
        self.to_possible_value()
            .map_or(String::new(), |v| v.get_name().to_string())
    }
}

/// `synthetic` or `none`: scenes built around the motion, or every grid unknown.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneArg {
    /// Walls, boxes and the --room scans placed outside the motion.
    Synthetic,
    /// Every grid unknown.
    None,
}
