//! The `wdrq` command line: argument definitions only (the work is in `commands`).

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};
use policy_core::header::Quantization;

use crate::plot::ImageSize;

mod train;

pub use train::{DiameterArg, LossArg, RecipeArg, ShapingArg, TrainArgs, TrainPresetArg};

/// Train, evaluate, export and inspect risk-averse path-planning policies (DQN and DRDQN).
#[derive(Debug, Parser)]
#[command(name = "wdrq", version, about)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train a DQN or DRDQN policy, evaluate it and export the float model.
    Train(Box<TrainArgs>),
    /// Evaluate a model: reached / collided / wandered and total reward.
    Eval(EvalArgs),
    /// Quantize a float model to int8 or int16 (or re-export f32).
    Export(ExportArgs),
    /// Print a model's header (and optionally its weights) as text or JSON.
    Inspect(InspectArgs),
    /// Turn a network trained elsewhere (safetensors) into a float model file.
    Import(ImportArgs),
    /// Q-values and greedy actions of a model for states read from a CSV file.
    QValues(QValuesArgs),
    /// Lipschitz bounds of a model's Q-network.
    Lipschitz(LipschitzArgs),
    /// Measure training, DR-target and evaluation throughput.
    Bench(BenchArgs),
    /// The paper's study: train its models, evaluate them, write tables, figures, results.json.
    Reproduce(ReproduceArgs),
    /// Generate the results page (docs/RESULTS.md) from a study's results.json.
    Report(ReportArgs),
    /// Value-iteration oracle with the true noise: flat-cost study, learned-vs-oracle gap.
    Oracle(OracleArgs),
    /// Policy figure: greedy actions, greedy value and noisy rollouts (PNG and SVG).
    Plot(PlotArgs),
    /// Training curves from the `<out>.curves/` CSV files of `wdrq train` (PNG and SVG).
    PlotCurves(PlotCurvesArgs),
}

/// A named study size (`wdrq reproduce --preset`); `reproduce::PresetSpec::of` says what each
/// holds. Defined here so that the command line imports nothing from the modules that read it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, ValueEnum)]
pub enum Preset {
    /// Seconds; for the test suite (numbers meaningless).
    Tiny,
    /// Under 10 minutes on 2 cores.
    Quick,
    /// The main job's budget for every model, 1e5 evaluation episodes (about half an hour).
    Medium,
    /// The paper's step counts and full N = 1e4 samples (many hours).
    Paper,
}

impl Preset {
    /// CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Tiny => "tiny",
            Self::Quick => "quick",
            Self::Medium => "medium",
            Self::Paper => "paper",
        }
    }
}

/// `wdrq reproduce`.
#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// Study size.
    #[arg(long, value_enum, default_value_t = Preset::Quick)]
    pub preset: Preset,
    /// Output directory (models, curves, figures, results.json, tables.md).
    #[arg(long, default_value = "wdrq-study")]
    pub out: PathBuf,
    /// Extra evaluation noise: a CSV/JSON file of samples (repeatable).
    #[arg(long, value_name = "FILE")]
    pub eval_noise_file: Vec<PathBuf>,
    /// Training seed of every model.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Skip the value-iteration oracle.
    #[arg(long)]
    pub no_oracle: bool,
    /// Directory with the authors' published networks (`dqn`, `drdqn-eps0`,
    /// `drdqn-eps0.067` `.safetensors`); default `../shared/authors-weights` when it exists,
    /// else their rows are left out with a note.
    #[arg(long, value_name = "DIR")]
    pub authors_weights: Option<PathBuf>,
    /// Train every model with N seeds (--seed, --seed + 1, ...); the tables then give the
    /// mean and a 95% confidence interval across seeds.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seeds: usize,
    /// Write the study to DIR as independent jobs (plan.json, jobs.txt) and print their
    /// estimated cost, critical path and makespans; nothing is trained.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["run_job", "merge"])]
    pub plan: Option<PathBuf>,
    /// Run one job of the plan in DIR (skipped when its outputs are there; a killed
    /// training resumes from its checkpoint).
    #[arg(long, num_args = 2, value_names = ["DIR", "ID"], conflicts_with = "merge")]
    pub run_job: Option<Vec<String>>,
    /// Gather the finished jobs of the plan in DIR into DIR/results.json and DIR/tables.md.
    #[arg(long, value_name = "DIR")]
    pub merge: Option<PathBuf>,
}

/// `wdrq report`.
#[derive(Debug, Clone, Args)]
pub struct ReportArgs {
    /// A study's results.json.
    #[arg(long)]
    pub results: PathBuf,
    /// The page to write; figures are copied to `results-figures/` beside it.
    #[arg(long, default_value = "docs/RESULTS.md")]
    pub out: PathBuf,
}

/// The `--quant` parser: a weight format by its policy-core name, with the names listed in
/// `--help` and in the error.
fn quantization_parser() -> impl clap::builder::TypedValueParser<Value = Quantization> {
    use clap::builder::TypedValueParser as _;
    clap::builder::PossibleValuesParser::new(Quantization::NAMES)
        .try_map(|name| name.parse::<Quantization>())
}

/// Which activation tensors the quantizer scales per unit (`policy_core::quantize::ChannelScales`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ChannelScalesArg {
    /// One scale per tensor.
    Tensor,
    /// Per unit for 16-bit activations only.
    Wide,
    /// Per unit everywhere (better int8 agreement; see fixtures/README.md for the trade-off).
    All,
}

impl From<ChannelScalesArg> for policy_core::quantize::ChannelScales {
    fn from(arg: ChannelScalesArg) -> Self {
        match arg {
            ChannelScalesArg::Tensor => Self::PerTensor,
            ChannelScalesArg::Wide => Self::Wide,
            ChannelScalesArg::All => Self::All,
        }
    }
}

/// Where training noise samples come from.
#[derive(Debug, Clone, Args)]
pub struct NoiseArgs {
    /// CSV (`w_x,w_y` per line) or JSON file of noise samples.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["noise_cov", "noise"])]
    pub noise_file: Option<PathBuf>,
    /// Generate Gaussian samples N(0, S I).
    #[arg(long, value_name = "S", conflicts_with = "noise")]
    pub noise_cov: Option<f32>,
    /// Generate samples from a family: gaussian:S, laplace:S, uniform:S, mixture:S,
    /// drift:S:BX,BY or zero.
    #[arg(long, value_name = "SPEC")]
    pub noise: Option<String>,
    /// Number of generated samples.
    #[arg(long, value_name = "N", default_value_t = 10_000)]
    pub noise_count: usize,
}

/// `wdrq eval`'s default episode seed (calibration selection warns when it validates on it).
pub const EVAL_DEFAULT_SEED: u64 = 1;

/// `wdrq eval`.
#[derive(Debug, Clone, Args)]
pub struct EvalArgs {
    /// Model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Episodes.
    #[arg(long, default_value_t = 10_000)]
    pub episodes: usize,
    /// Evaluation ("true") noise.
    #[command(flatten)]
    pub noise: NoiseArgs,
    /// Scene generator: authors, uniform, uniform:MIN_SEP, or a TOML/JSON scene file.
    #[arg(long, default_value = "authors")]
    pub scenes: String,
    /// Seed.
    #[arg(long, default_value_t = EVAL_DEFAULT_SEED)]
    pub seed: u64,
    /// Inference path (a float model is quantized on the fly for i8/i16).
    #[arg(long, value_parser = quantization_parser())]
    pub quant: Option<Quantization>,
    /// Calibration states for on-the-fly quantization.
    #[arg(long, default_value_t = policy_core::calibration::DEFAULT_STATES)]
    pub calibration_states: usize,
    /// Which activation tensors on-the-fly quantization scales per unit.
    #[arg(long, value_enum, default_value = "wide")]
    pub channel_scales: ChannelScalesArg,
    /// Worker threads.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `wdrq export`.
#[derive(Debug, Clone, Args)]
pub struct ExportArgs {
    /// Float model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Weight format of a `.wdrq` output (required for `--format wdrq`; for `--format c`,
    /// omitted means the model file as it is).
    #[arg(long, value_parser = quantization_parser())]
    pub quant: Option<Quantization>,
    /// Output file format: a policy-core model, the float network as safetensors (PyTorch's
    /// `[out, in]` layout, conventions in the metadata), or the model file as a C array
    /// (`--out model.c` also writes `model.h`).
    #[arg(long, value_enum, default_value_t = ExportFormatArg::Wdrq)]
    pub format: ExportFormatArg,
    /// Name of the C array (`--format c`); its length is `<name>_len`.
    #[arg(long, default_value = "wdrq_model")]
    pub c_symbol: String,
    /// Calibration states drawn from the scene generator.
    #[arg(long, default_value_t = policy_core::calibration::DEFAULT_STATES)]
    pub calibration_states: usize,
    /// Which activation tensors get one scale per unit.
    #[arg(long, value_enum, default_value = "wide")]
    pub channel_scales: ChannelScalesArg,
    /// Scene generator for calibration.
    #[arg(long, default_value = "authors")]
    pub scenes: String,
    /// Seed for calibration states (the first draw's, with `--calibration-draws`).
    #[arg(long, default_value_t = policy_core::calibration::DEFAULT_SEED)]
    pub seed: u64,
    /// Calibration draws to choose from (seeds `--seed`, `--seed` + 1, ...): each quantized
    /// model runs `--select-episodes` validation episodes and the one reaching the goal most
    /// often is kept. 1: the draw of `--seed`, nothing run.
    #[arg(long, default_value_t = 1)]
    pub calibration_draws: usize,
    /// Validation episodes per calibration draw.
    #[arg(long, default_value_t = 20_000)]
    pub select_episodes: usize,
    /// Seed of the validation episodes; keep it apart from the seeds the export is evaluated
    /// on (`wdrq eval` defaults to 1).
    #[arg(long, default_value_t = 424_242)]
    pub select_seed: u64,
    /// Gaussian noise covariance of the validation episodes (0: none).
    #[arg(long, default_value_t = 0.15)]
    pub select_noise_cov: f32,
    /// Quantization-aware fine-tuning rounds after quantizing (int8 weights only; 0: none).
    #[arg(long, default_value_t = 0)]
    pub fine_tune_rounds: usize,
    /// States drawn for fine-tuning (a further quarter of this is held out for validation).
    #[arg(long, default_value_t = 65536)]
    pub fine_tune_states: usize,
    /// Output model file.
    #[arg(long)]
    pub out: PathBuf,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// Output format of `wdrq export`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExportFormatArg {
    /// A policy-core model file.
    Wdrq,
    /// safetensors (float weights only).
    Safetensors,
    /// C source: the model file as an aligned `const uint8_t` array, and its header.
    C,
}

/// Conventions preset of `wdrq import`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ImportPresetArg {
    /// The paper authors' published networks (fc1..fc3 or a value/adv dueling head, output
    /// i the move at pi/2 + i pi/4, output 8 null, raw metres, the authors' reward).
    Authors,
    /// Files written by `wdrq export --format safetensors` (read from their metadata).
    Wdrq,
}

/// Input convention of an imported network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ImportInputArg {
    /// The 8 raw state values in metres (the normalisation is folded into the first layer).
    Raw,
    /// policy-core's normalised state `(s - offset) * scale` of the map box.
    Normalised,
}

/// `wdrq import`.
#[derive(Debug, Clone, Args)]
pub struct ImportArgs {
    /// The safetensors file.
    pub file: PathBuf,
    /// Output model file.
    #[arg(long)]
    pub out: PathBuf,
    /// Conventions preset; flags below override single conventions. Without a preset a file
    /// written by `wdrq export --format safetensors` is recognised by its metadata.
    #[arg(long, value_enum)]
    pub preset: Option<ImportPresetArg>,
    /// Names of the three Linear layers (tensors NAME.weight `[out, in]` and NAME.bias).
    #[arg(long, value_delimiter = ',', value_name = "L1,L2,L3")]
    pub layers: Option<Vec<String>>,
    /// A dueling head: names of the value and advantage layers (replaces the third layer).
    #[arg(long, value_delimiter = ',', value_name = "VALUE,ADV")]
    pub dueling: Option<Vec<String>>,
    /// Our action index of each output in order, e.g. `2,3,4,5,6,7,0,1,8` (8 = null).
    #[arg(long, conflicts_with = "output_angles")]
    pub output_order: Option<String>,
    /// The move of each output as an angle in degrees from +x, counter-clockwise, or
    /// `null`, e.g. `90,135,180,225,270,315,0,45,null`.
    #[arg(long)]
    pub output_angles: Option<String>,
    /// What the network's inputs are.
    #[arg(long, value_enum)]
    pub input: Option<ImportInputArg>,
    /// Scene generator or scene file the network was trained for (stored in the header).
    #[arg(long, default_value = "authors")]
    pub scenes: String,
    /// Reward constants it was trained with (default: authors with --preset authors, else
    /// paper).
    #[arg(long, value_enum)]
    pub reward: Option<RewardArg>,
    /// Learner recorded in the header (default: dqn for a dueling head, else drdqn).
    #[arg(long, value_enum)]
    pub algo: Option<crate::train::Algo>,
    /// Wasserstein radius recorded in the header.
    #[arg(long, default_value_t = 0.0)]
    pub epsilon: f32,
    /// Discount factor recorded in the header.
    #[arg(long, default_value_t = 0.9)]
    pub gamma: f32,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `wdrq inspect`.
#[derive(Debug, Clone, Args)]
pub struct InspectArgs {
    /// Model file.
    pub model: PathBuf,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
    /// Include every weight (JSON arrays, for numpy).
    #[arg(long)]
    pub weights: bool,
}

/// `wdrq q-values`.
#[derive(Debug, Clone, Args)]
pub struct QValuesArgs {
    /// Model file.
    #[arg(long)]
    pub model: PathBuf,
    /// CSV of raw states in metres, 8 values a line (robot x, y, goal x, y, obstacle 1 x, y,
    /// obstacle 2 x, y); `#` starts a comment.
    #[arg(long)]
    pub states: PathBuf,
    /// JSON output (Q-values, output integers of integer networks, actions).
    #[arg(long)]
    pub json: bool,
}

/// `wdrq lipschitz`.
#[derive(Debug, Clone, Args)]
pub struct LipschitzArgs {
    /// Float model file.
    pub model: PathBuf,
    /// Estimators to run (default: all three).
    #[arg(long, value_enum)]
    pub method: Vec<crate::lipschitz::LipschitzMethod>,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

/// `wdrq bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Scale the workloads (1.0 = the README's figures; at most 1000).
    #[arg(long, default_value_t = 1.0)]
    pub scale: f64,
    /// Measure the dual DR target instead: step cost against the Lipschitz target, and the
    /// value as the candidate set grows.
    #[arg(long)]
    pub dual: bool,
    /// Float model whose network the candidate-set study uses (default: untrained).
    #[arg(long, value_name = "FILE", requires = "dual")]
    pub dual_model: Option<PathBuf>,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

/// `wdrq oracle`.
#[derive(Debug, Clone, Args)]
pub struct OracleArgs {
    /// What to compute.
    #[command(subcommand)]
    pub command: OracleCommand,
}

/// `wdrq oracle` subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum OracleCommand {
    /// Reached / collided / wandered of the optimal greedy policy for each flat step cost.
    FlatCost(OracleFlatCostArgs),
    /// Learned policies versus the oracle over many scenes.
    Compare(OracleCompareArgs),
}

/// Named reward constants (the oracle's objective, an imported network's header).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RewardArg {
    /// The paper's constants (scale 1, goal tanh at R_goal).
    Paper,
    /// The authors' code (scale 0.1, goal tanh at 0.95 R_goal).
    Authors,
}

impl RewardArg {
    /// The constants this name stands for.
    pub fn params(self) -> policy_core::reward::RewardParams {
        match self {
            Self::Paper => policy_core::reward::RewardParams::paper(),
            Self::Authors => policy_core::reward::RewardParams::authors(),
        }
    }
}

/// Settings every oracle subcommand shares.
#[derive(Debug, Clone, Args)]
pub struct OracleSolveArgs {
    /// True noise: gaussian:S, laplace:S, uniform:S, mixture:S, drift:S:BX,BY or zero.
    #[arg(long, default_value = "gaussian:0.15")]
    pub noise: String,
    /// Noise samples per expectation in the Bellman backup.
    #[arg(long, default_value_t = 64)]
    pub samples: usize,
    /// Discount factor.
    #[arg(long, default_value_t = 0.9)]
    pub gamma: f32,
    /// Stop value iteration when the sup-norm change falls below this.
    #[arg(long, default_value_t = 1e-4)]
    pub tolerance: f32,
    /// Value-iteration sweep limit.
    #[arg(long, default_value_t = 1000)]
    pub max_iterations: usize,
    /// Seed of episodes, scenes and the oracle's noise samples.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// `wdrq oracle flat-cost`.
#[derive(Debug, Clone, Args)]
pub struct OracleFlatCostArgs {
    /// Flat costs subtracted per step, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0335, 0.335, 2.0])]
    pub costs: Vec<f32>,
    /// TOML/JSON scene file (default: the paper's scene); its dynamics are used too.
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// Grid spacing h.
    #[arg(long, default_value_t = 0.1)]
    pub grid: f32,
    /// Evaluation episodes per flat cost.
    #[arg(long, default_value_t = 10_000)]
    pub episodes: usize,
    /// Reward constants.
    #[arg(long, value_enum, default_value_t = RewardArg::Paper)]
    pub reward: RewardArg,
    /// Shared oracle settings.
    #[command(flatten)]
    pub solve: OracleSolveArgs,
}

/// `wdrq oracle compare`.
#[derive(Debug, Clone, Args)]
pub struct OracleCompareArgs {
    /// Model files to compare (repeat the flag); the first one's reward and dynamics are
    /// the oracle's.
    #[arg(long = "model", value_name = "FILE", required = true)]
    pub models: Vec<PathBuf>,
    /// Number of scenes.
    #[arg(long, default_value_t = 1000)]
    pub scenes: usize,
    /// Episodes per scene and policy.
    #[arg(long, default_value_t = 10)]
    pub episodes_per_scene: usize,
    /// Scene generator: authors, uniform, uniform:MIN_SEP, or a TOML/JSON scene file.
    #[arg(long, default_value = "authors")]
    pub generator: String,
    /// Grid spacing h.
    #[arg(long, default_value_t = 0.25)]
    pub grid: f32,
    /// Shared oracle settings.
    #[command(flatten)]
    pub solve: OracleSolveArgs,
}

/// Parses `X,Y` into a position.
pub fn parse_xy(s: &str) -> Result<(f32, f32), String> {
    let (x, y) = s
        .split_once(',')
        .ok_or_else(|| format!("{s:?}: expected X,Y, e.g. -8,-6"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{s:?}: {v:?} is not a finite number"))
    };
    Ok((parse(x)?, parse(y)?))
}

/// `wdrq plot`.
#[derive(Debug, Clone, Args)]
pub struct PlotArgs {
    /// Model file (repeat for side-by-side columns, e.g. a DQN and a DRDQN model).
    #[arg(long = "model", value_name = "FILE", required = true)]
    pub models: Vec<PathBuf>,
    /// Column title of each `--model`, in order (default: the file name).
    #[arg(long = "label", value_name = "NAME")]
    pub labels: Vec<String>,
    /// Scene file (TOML or JSON); it also brings the dynamics. Default: the first model's
    /// training scene and dynamics.
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// Output PNG; the SVG is written next to it.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Start of the rollouts.
    #[arg(long, value_name = "X,Y", default_value = "-8,8", value_parser = parse_xy,
          allow_hyphen_values = true)]
    pub start: (f32, f32),
    /// Noisy rollouts per model.
    #[arg(long, default_value_t = 20)]
    pub rollouts: usize,
    /// Rollout noise (default N(0, 0.15 I)).
    #[command(flatten)]
    pub noise: NoiseArgs,
    /// Step limit per rollout.
    #[arg(long, default_value_t = 50)]
    pub max_steps: usize,
    /// Image size in pixels (default: 520 wide per model, 1440 high).
    #[arg(long, value_name = "WxH")]
    pub size: Option<ImageSize>,
    /// Seed of the rollout noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Arrows per side of the action field.
    #[arg(long, default_value_t = 20)]
    pub arrows: usize,
    /// Cells per side of the value heatmap.
    #[arg(long, default_value_t = 60)]
    pub heat_cells: usize,
    /// Figure title (default: a description of the rollout settings).
    #[arg(long)]
    pub title: Option<String>,
}

/// `wdrq plot-curves`.
#[derive(Debug, Clone, Args)]
pub struct PlotCurvesArgs {
    /// A run's `.curves` directory, or its model file with the directory beside it (repeat
    /// to compare runs).
    #[arg(long = "curves", value_name = "DIR", required = true)]
    pub runs: Vec<PathBuf>,
    /// Legend label of each `--curves`, in order (default: the directory name).
    #[arg(long = "label", value_name = "NAME")]
    pub labels: Vec<String>,
    /// Output PNG; the SVG is written next to it.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Image size in pixels.
    #[arg(long, value_name = "WxH", default_value = "1200x1300")]
    pub size: ImageSize,
}
