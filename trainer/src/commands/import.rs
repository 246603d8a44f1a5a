//! `wdrq import`: runs [`crate::import`] on a file and writes and reports the model.

use serde_json::json;

use crate::cli::ImportArgs;
use crate::files::write_atomic;
use crate::import::{import_bytes, Imported};
use crate::training::common::check_out_path;
use crate::CliResult;

/// Runs `wdrq import`.
pub fn run(a: &ImportArgs) -> CliResult<()> {
    check_out_path(&a.out)?;
    let bytes =
        crate::files::read_regular(&a.file).map_err(|e| format!("{}: {e}", a.file.display()))?;
    let Imported {
        model: out,
        spec,
        meta,
    } = import_bytes(&bytes, a)?;
    write_atomic(&a.out, &out)?;
    let report = json!({
        "out": a.out.display().to_string(),
        "bytes": out.len(),
        "layers": spec.layers,
        "dueling": spec.dueling,
        "output_order": spec.output_order,
        "raw_inputs": spec.raw_inputs,
        "algorithm": format!("{:?}", meta.algorithm),
        "epsilon": meta.epsilon,
        "label": meta.label,
    });
    if a.json {
        println!("{report}");
    } else {
        println!(
            "imported {} -> {} ({} bytes; outputs -> actions {:?}{}{})",
            a.file.display(),
            a.out.display(),
            out.len(),
            spec.output_order,
            if spec.dueling.is_some() {
                ", dueling head folded"
            } else {
                ""
            },
            if spec.raw_inputs {
                ", input normalisation folded"
            } else {
                ""
            },
        );
    }
    Ok(())
}
