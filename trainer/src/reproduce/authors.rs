//! The study's rows for the paper authors' published networks: imported from safetensors
//! with `wdrq import --preset authors` conventions and evaluated on the same episodes as
//! every trained row.

use std::path::{Path, PathBuf};

use policy_core::scene::Bounds;
use policy_core::state::InputNorm;

use crate::files::write_atomic;
use crate::interchange::{import_model, ImportSpec};
use crate::reproduce::{ModelResult, PresetSpec};
use crate::CliResult;

/// Where `wdrq reproduce` looks for the networks when `--authors-weights` is not given.
pub const DEFAULT_AUTHORS_WEIGHTS: &str = "../shared/authors-weights";

/// One published network: file stem, study id, label, short label, learner, radius.
struct AuthorsNet {
    stem: &'static str,
    id: &'static str,
    label: &'static str,
    short: &'static str,
    dueling: bool,
    epsilon: f32,
}

const NETS: [AuthorsNet; 3] = [
    AuthorsNet {
        stem: "dqn",
        id: "authors-dqn",
        label: "Authors' published network: DQN (paper row dqn)",
        short: "authors DQN",
        dueling: true,
        epsilon: 0.0,
    },
    AuthorsNet {
        stem: "drdqn-eps0",
        id: "authors-drdqn-eps0",
        label: "Authors' published network: DRDQN, eps 0 (paper row drdqn-0)",
        short: "authors eps 0",
        dueling: false,
        epsilon: 0.0,
    },
    AuthorsNet {
        stem: "drdqn-eps0.067",
        id: "authors-drdqn-eps0.067",
        label: "Authors' published network: DRDQN, eps 0.067 (paper row drdqn-0.067)",
        short: "authors eps 0.067",
        dueling: false,
        epsilon: 0.067,
    },
];

/// The directory to read: the given one (which must exist), else the default if present.
pub fn weights_dir(given: Option<&Path>) -> CliResult<Option<PathBuf>> {
    match given {
        Some(d) if d.is_dir() => Ok(Some(d.to_path_buf())),
        Some(d) => Err(format!(
            "--authors-weights {}: no such directory",
            d.display()
        )),
        None => {
            let d = PathBuf::from(DEFAULT_AUTHORS_WEIGHTS);
            Ok(d.is_dir().then_some(d))
        }
    }
}

/// The study id of the row of network `stem`.
pub fn row_id(stem: &str) -> Option<&'static str> {
    NETS.iter().find(|n| n.stem == stem).map(|n| n.id)
}

/// The networks found in `weights` (stems in table order) and a note for each one missing.
pub fn available(weights: Option<&Path>) -> (Vec<&'static str>, Vec<String>) {
    let Some(weights) = weights else {
        return (
            Vec::new(),
            vec![format!(
                "The authors' published networks were not found ({DEFAULT_AUTHORS_WEIGHTS} is \
                 missing and --authors-weights was not given); their rows are left out."
            )],
        );
    };
    let (mut found, mut notes) = (Vec::new(), Vec::new());
    for net in &NETS {
        let file = weights.join(format!("{}.safetensors", net.stem));
        if file.exists() {
            found.push(net.stem);
        } else {
            notes.push(format!(
                "{} is missing; row {} left out.",
                file.display(),
                net.id
            ));
        }
    }
    (found, notes)
}

/// Imports the published network `stem` from `weights` (the model goes to `dir/models/`) and
/// evaluates it on every column of `spec`.
pub fn row(
    weights: &Path,
    stem: &str,
    dir: &Path,
    spec: &PresetSpec,
    threads: Option<usize>,
) -> CliResult<ModelResult> {
    let net = NETS
        .iter()
        .find(|n| n.stem == stem)
        .ok_or_else(|| format!("no published network {stem:?}"))?;
    let norm = InputNorm::<8>::for_bounds(&Bounds::default()).map_err(|e| e.to_string())?;
    let file = weights.join(format!("{}.safetensors", net.stem));
    let bytes =
        crate::files::read_regular(&file).map_err(|e| format!("{}: {e}", file.display()))?;
    let meta = crate::import::authors_meta(&file, net.dueling, net.epsilon);
    let encoded = import_model(&bytes, &ImportSpec::authors(net.dueling), &norm, &meta)
        .map_err(|e| format!("{}: {e}", file.display()))?;
    let rel = format!("models/{}.wdrq", net.id);
    write_atomic(&dir.join(&rel), &encoded)?;
    eprintln!("reproduce: evaluating {}", net.id);
    let evals = super::study::evaluate_model(&encoded, spec, threads)?;
    Ok(ModelResult {
        id: net.id.into(),
        label: net.label.into(),
        short: net.short.into(),
        paper_row: None,
        train_command: format!(
            "wdrq import {} --preset authors --epsilon {} --out {rel}",
            file.display(),
            net.epsilon
        ),
        algo: if net.dueling {
            "authors-dqn"
        } else {
            "authors-drdqn"
        }
        .into(),
        dr_target: None,
        lipschitz_method: None,
        radius_rule: None,
        epsilon: net.epsilon as f64,
        final_l_h: None,
        final_penalty: None,
        late_robust_gap: None,
        late_lambda: None,
        steps: 0,
        train_seconds: 0.0,
        model_file: rel,
        evals,
        group: None,
        seed: None,
    })
}
