//! The study as independent jobs: what each job reads and writes, what it waits for, what it
//! costs, and how long the whole takes on N cores.
//!
//! A plan is data (`plan.json` in the study directory). `wdrq reproduce --plan DIR` writes it,
//! `--run-job DIR ID` runs one job of it and `--merge DIR` assembles `results.json`; the
//! single-process `wdrq reproduce` runs the same jobs in plan order, so both give the same
//! numbers by construction.

use serde::{Deserialize, Serialize};

use super::preset::{Preset, PresetSpec};
use crate::cli::{RecipeArg, TrainArgs};
use crate::train::{Algo, DrTarget};

/// The plan file's name in the study directory.
pub const PLAN_FILE: &str = "plan.json";

/// Version of the plan format.
pub const PLAN_VERSION: u32 = 1;

/// What a job does.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JobKind {
    /// Train one model of the preset with one seed (`wdrq train ... --resume`).
    Train {
        /// The preset's model id.
        model: String,
        /// The training seed.
        seed: u64,
    },
    /// Evaluate one trained model on one noise column.
    Eval {
        /// The instance (model and seed) evaluated.
        instance: String,
        /// Index into the study's columns.
        column: usize,
    },
    /// Import one of the authors' published networks and evaluate it on every column.
    Authors {
        /// File stem in the weights directory (`dqn`, `drdqn-eps0`, `drdqn-eps0.067`).
        net: String,
    },
    /// The value-iteration oracle and the flat-cost study over every model.
    Oracle,
    /// Gather every job's output into `results.json`, `tables.md` and the figures.
    Merge,
}

/// One job: a plain command line, its files and its dependencies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Job {
    /// Unique id (`train-dqn`, `eval-dqn-3`, `oracle`, `merge`, ...).
    pub id: String,
    /// What it does.
    pub job: JobKind,
    /// The command that runs it (`wdrq reproduce --run-job DIR ID`).
    pub command: Vec<String>,
    /// For training jobs, the `wdrq train` command the job runs.
    pub detail: Option<Vec<String>>,
    /// Files it reads, relative to the study directory (besides `plan.json`).
    pub inputs: Vec<String>,
    /// Files it writes, relative to the study directory; all present means done.
    pub outputs: Vec<String>,
    /// Jobs that must have finished first.
    pub deps: Vec<String>,
    /// Estimated CPU seconds (see [`Cost`]).
    pub cpu_seconds: f64,
    /// Cores the job can keep busy.
    pub threads: usize,
}

impl Job {
    /// Estimated wall seconds with `cores` cores: the CPU seconds spread evenly over at most
    /// [`Job::threads`] of them (optimistic for jobs with serial parts).
    pub fn wall_seconds(&self, cores: usize) -> f64 {
        let used = cores.clamp(1, self.threads.max(1)) as f64;
        self.cpu_seconds / used
    }
}

/// The whole study.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Format version.
    pub version: u32,
    /// The preset, with any extra noise files among its columns.
    pub spec: PresetSpec,
    /// Training seeds of every model.
    pub seeds: Vec<u64>,
    /// `--threads` given to every job, if any.
    pub threads: Option<usize>,
    /// Whether the oracle was left out.
    pub no_oracle: bool,
    /// The authors' weights directory, if one was found when planning.
    pub authors_weights: Option<String>,
    /// Notes for the results page (e.g. missing authors' networks).
    pub notes: Vec<String>,
    /// When the plan was written (seconds since the Unix epoch); a merge's wall time counts
    /// from here.
    pub created_unix: u64,
    /// Jobs in an order where every job comes after its dependencies.
    pub jobs: Vec<Job>,
}

/// Longest name a plan may give a file or directory of the study (a model id, an instance).
pub const MAX_NAME_LEN: usize = 100;

/// Why `name` cannot be one component of a path inside the study directory, if it cannot:
/// it must be 1 to [`MAX_NAME_LEN`] ASCII letters, digits, `-`, `_` and `.`, not starting
/// with `.` (so never `.`, `..` or hidden), hence no separator, NUL or drive.
pub fn plain_name_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        Some("is empty".into())
    } else if name.len() > MAX_NAME_LEN {
        Some(format!("is longer than {MAX_NAME_LEN} bytes"))
    } else if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
    {
        Some(format!(
            "holds {c:?}: a name in the study directory takes only ASCII letters, digits, \
             '-', '_' and '.'"
        ))
    } else if name.starts_with('.') {
        Some("starts with '.' ('..' would leave the study directory)".into())
    } else {
        None
    }
}

/// Why the relative path `path` (components separated by `/`) could lead out of the study
/// directory, if it could: each component must be a plain name ([`plain_name_problem`]).
fn relative_path_problem(path: &str) -> Option<String> {
    path.split('/').find_map(|part| {
        plain_name_problem(part).map(|why| format!("has a component {part:?} that {why}"))
    })
}

impl Plan {
    /// Refuses a plan with a name that would become a path outside the study directory (or
    /// no valid name at all): every model id, instance and network name must be a plain
    /// name, every input and output a relative path of plain names. The error names the job
    /// (or model) and the field.
    pub fn check_names(&self) -> Result<(), String> {
        let bad = |what: String, field: &str, value: &str, why: String| {
            Err(format!(
                "{what}: field `{field}` is {value:?}, which {why}; names in a plan must \
                 stay inside its directory"
            ))
        };
        for job in &self.jobs {
            let what = || format!("job {:?}", job.id);
            let name = match &job.job {
                JobKind::Train { model, .. } => Some(("model", model)),
                JobKind::Eval { instance, .. } => Some(("instance", instance)),
                JobKind::Authors { net } => Some(("net", net)),
                JobKind::Oracle | JobKind::Merge => None,
            };
            if let Some((field, value)) = name {
                if let Some(why) = plain_name_problem(value) {
                    return bad(what(), field, value, why);
                }
            }
            for (field, paths) in [("inputs", &job.inputs), ("outputs", &job.outputs)] {
                for path in paths {
                    if let Some(why) = relative_path_problem(path) {
                        return bad(what(), field, path, why);
                    }
                }
            }
        }
        for (k, m) in self.spec.models.iter().enumerate() {
            if let Some(why) = plain_name_problem(&m.id) {
                return bad(format!("spec.models[{k}]"), "id", &m.id, why);
            }
        }
        Ok(())
    }

    /// The job `id`.
    pub fn job(&self, id: &str) -> Option<&Job> {
        self.jobs.iter().find(|j| j.id == id)
    }

    /// The instance id of `model` trained with `seed`: the model id for a one-seed study (as
    /// the single-process study always named them), `model-s<seed>` otherwise.
    pub fn instance(&self, model: &str, seed: u64) -> String {
        instance_id(model, seed, self.seeds.len())
    }

    /// Total estimated CPU seconds.
    pub fn cpu_seconds(&self) -> f64 {
        self.jobs.iter().map(|j| j.cpu_seconds).sum()
    }

    /// The longest chain of dependent jobs, each with all the cores it can use: no number of
    /// cores finishes sooner. Returns its length in seconds and its job ids.
    pub fn critical_path(&self) -> (f64, Vec<String>) {
        let mut finish: Vec<(f64, Option<usize>)> = Vec::with_capacity(self.jobs.len());
        for job in &self.jobs {
            let (start, from) = job
                .deps
                .iter()
                .filter_map(|d| self.jobs.iter().position(|j| &j.id == d))
                .map(|k| (finish[k].0, Some(k)))
                .fold((0.0, None), |a, b| if b.0 > a.0 { b } else { a });
            finish.push((start + job.wall_seconds(job.threads), from));
        }
        let Some(mut at) = (0..finish.len()).max_by(|&a, &b| finish[a].0.total_cmp(&finish[b].0))
        else {
            return (0.0, Vec::new());
        };
        let total = finish[at].0;
        let mut path = vec![self.jobs[at].id.clone()];
        while let Some(prev) = finish[at].1 {
            path.push(self.jobs[prev].id.clone());
            at = prev;
        }
        path.reverse();
        (total, path)
    }

    /// Estimated makespan on `cores` cores: list scheduling, each job taking
    /// `min(threads, cores)` cores as soon as its dependencies are done and that many are
    /// free, earlier jobs of the plan first.
    pub fn makespan(&self, cores: usize) -> f64 {
        let cores = cores.max(1);
        let deps: Vec<Vec<usize>> = self
            .jobs
            .iter()
            .map(|job| {
                job.deps
                    .iter()
                    .filter_map(|d| self.jobs.iter().position(|j| &j.id == d))
                    .collect()
            })
            .collect();
        let mut done: Vec<Option<f64>> = vec![None; self.jobs.len()];
        let mut pending: Vec<usize> = (0..self.jobs.len()).collect();
        // (end time, cores, job) of what runs now.
        let mut running: Vec<(f64, usize, usize)> = Vec::new();
        let mut now = 0.0_f64;
        loop {
            let mut free = cores - running.iter().map(|r| r.1).sum::<usize>();
            pending.retain(|&k| {
                let want = self.jobs[k].threads.clamp(1, cores);
                let ready = deps[k].iter().all(|&d| done[d].is_some_and(|t| t <= now));
                if ready && want <= free {
                    free -= want;
                    running.push((now + self.jobs[k].wall_seconds(want), want, k));
                    false
                } else {
                    true
                }
            });
            let Some(next) = running.iter().map(|r| r.0).min_by(f64::total_cmp) else {
                // Nothing runs: either all is done, or the rest waits on a missing job.
                break;
            };
            now = next;
            running.retain(|&(end, _, k)| {
                if end <= now {
                    done[k] = Some(end);
                    false
                } else {
                    true
                }
            });
        }
        done.into_iter().flatten().fold(0.0, f64::max)
    }
}

/// See [`Plan::instance`].
pub fn instance_id(model: &str, seed: u64, seeds: usize) -> String {
    if seeds <= 1 {
        model.to_string()
    } else {
        format!("{model}-s{seed}")
    }
}

/// The cost model behind every estimate: CPU seconds per unit of work, from the `medium`
/// study of 2026-12-17 on the 2-core AMD EPYC reference machine (`docs/results-figures/
/// results.json`: each model's `train_seconds`, the evaluation and oracle wall times), with
/// the paper preset's larger per-step work scaled from `docs/BENCHMARKS.md`'s throughputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cost;

impl Cost {
    /// Paper-recipe DQN: 141.3 s for 300,000 steps, one core.
    pub const DQN_STEP: f64 = 141.3 / 300_000.0;
    /// Paper-recipe DRDQN with 64 atoms (Lipschitz target): ~380 s for 60,000 steps, one
    /// core for the step loop.
    pub const DRDQN_ATOMS_STEP: f64 = 380.0 / 60_000.0;
    /// The dual target with 64 atoms: 466.3 s for 60,000 steps.
    pub const DUAL_64_STEP: f64 = 466.3 / 60_000.0;
    /// Next-state evaluations of a DR target per CPU second (2.0e6/s on 2 threads).
    pub const DR_EVALS_PER_CPU_SECOND: f64 = 1.0e6;
    /// The fitted recipe: 363 s for 3,000 steps on 2 cores (dual target), 177 s at eps 0.
    pub const FITTED_STEP: f64 = 2.0 * 363.0 / 3_000.0;
    /// The fitted recipe at eps 0 (the mean target).
    pub const FITTED_MEAN_STEP: f64 = 2.0 * 177.0 / 3_000.0;
    /// One evaluation episode (about 20 steps of a network and the simulator): 1e5-episode
    /// columns ran at about 27 us an episode on 2 cores.
    pub const EVAL_EPISODE: f64 = 54e-6;
    /// The oracle per scene: 429 s for 200 scenes on 2 cores (0.25 m grid).
    pub const ORACLE_SCENE: f64 = 2.0 * 429.0 / 200.0;
    /// Merging, tables and figures.
    pub const MERGE: f64 = 30.0;

    /// CPU seconds and usable threads of the training `args` (a preset's `wdrq train` flags as
    /// the CLI parsed them).
    pub fn train(args: &TrainArgs, preset: Preset) -> (f64, usize) {
        let steps = args.steps.unwrap_or(0) as f64;
        if args.recipe == RecipeArg::Fitted {
            let per = if args.epsilon == Some(0.0) {
                Self::FITTED_MEAN_STEP
            } else {
                Self::FITTED_STEP
            };
            return (steps * per, 2);
        }
        if args.algo == Algo::Dqn {
            return (steps * Self::DQN_STEP, 1);
        }
        let atoms = args.noise_atoms.unwrap_or(64) as f64;
        if args.full_samples {
            // Every step evaluates the batch's next states against all 1e4 samples; that part
            // spreads over threads, the rest is the DQN step.
            let batch = 32.0;
            let per = Self::DQN_STEP + batch * 1e4 / Self::DR_EVALS_PER_CPU_SECOND;
            return (steps * per, 32);
        }
        if args.dr_target == DrTarget::Dual {
            // The dual's candidate set grows with the square of the atom count.
            let per = Self::DUAL_64_STEP * (atoms / 64.0).powi(2);
            let threads = if preset == Preset::Paper { 32 } else { 2 };
            return (steps * per, threads);
        }
        (steps * Self::DRDQN_ATOMS_STEP * (atoms / 64.0), 1)
    }
}
