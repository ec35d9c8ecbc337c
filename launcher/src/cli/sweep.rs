//! Flags of `fleet sweep`.

use super::*;

/// `fleet sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// The scenario file every point starts from.
    pub scenario: PathBuf,
    /// A swept parameter, PATH=VALUES (repeatable; the grid is every combination): PATH is a
    /// dotted path into the scenario file (`plant.torque_limit`, `gains.k1`,
    /// `gains.robot.0.k2`, `simulation.control_period_s`, `chaos.fault.0.rate`; numbers index
    /// arrays), VALUES a comma-separated list (`100,200,500`) or `lin:START:STOP:N` /
    /// `log:START:STOP:N`. A number for an array field sets every entry
    /// (`plant.torque_limit=300` is `[300, 300]`).
    #[arg(long = "param", value_name = "PATH=VALUES", required = true)]
    pub params: Vec<String>,
    /// A point converges when its formation error at T is below this (rad).
    #[arg(long, default_value_t = 1e-3)]
    pub tolerance: f64,
    /// Horizon of every point (s; default: the scenario's).
    #[arg(long)]
    pub horizon: Option<f64>,
    /// The pictures' axes: one or two of the --param paths (default: the first two with more
    /// than one value). The others are fixed or marginalised (the lowest error over them).
    #[arg(long, value_delimiter = ',', value_name = "PATH")]
    pub axes: Vec<String>,
    /// Output folder: sweep.csv, sweep.json, report.md, heatmap.png/svg, line.png/svg, and
    /// points/<id>/ (each point's scenario.toml and metrics.json). Points already there with
    /// the same scenario are not run again.
    #[arg(long, default_value = "out/sweep")]
    pub out: PathBuf,
    /// Points run at once (default: every core; each point on one thread).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Skip the pictures.
    #[arg(long)]
    pub no_figures: bool,
    /// Parameters that follow swept ones (set by presets such as `fleet chaos sweep`).
    #[arg(skip)]
    pub derived: Vec<Derived>,
}

/// A parameter that follows a swept one: `path` = `factor` × the value at `of` (a preset's
/// rule, e.g. `fleet chaos sweep`'s jitter as a fraction of the delay). Applied to every point
/// after the swept values, so each point's scenario.toml holds the result.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Derived {
    /// The field set.
    pub path: String,
    /// Its factor.
    pub factor: f64,
    /// The field it follows.
    pub of: String,
}

impl std::fmt::Display for Derived {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "`{}` = {} × `{}`", self.path, self.factor, self.of)
    }
}
