//! `wdrq.train`: `wdrq train` with the CLI's options as keywords, a progress callback and a
//! clean stop on Ctrl-C.
//!
//! The run goes on a worker thread; the calling (main) thread keeps the GIL released except to
//! call the callback and to check for signals, because Python runs its signal handlers only on
//! the main thread. A KeyboardInterrupt (or an exception from the callback) asks the run to
//! stop: it writes its checkpoint and ends, and the exception is raised with the checkpoint
//! still on disk, so `wdrq.train(..., resume=True)` continues it.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Mutex};
use std::time::Duration;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use trainer::cli::Command;
use trainer::files::side_file;
use trainer::training::{run_with, TrainProgress};

use crate::cli::{cli_args, parse_cli};
use crate::errors::wdrq_error;
use crate::model::Model;

/// How often the waiting main thread looks for Ctrl-C.
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Trains a policy like `wdrq train --out OUT ...` and returns the written `Model`; the
/// summary is written next to it (`OUT` with extension `.json`).
///
/// Options are the CLI's flags as keywords (`steps=20000`, `algo="dqn"`, `recipe="paper"`,
/// `epsilon=0.067`, `resume=True`, ...). `progress`, if given, is called with a dict
/// `{"step", "steps", "goal_rate"}` every `progress_every` steps and at the end; an exception
/// from it, or Ctrl-C, stops the run after writing its checkpoint (`OUT.ckpt`).
#[pyfunction]
#[pyo3(signature = (out, *, progress = None, progress_every = 1000, **options))]
pub fn train(
    py: Python<'_>,
    out: PathBuf,
    progress: Option<Py<PyAny>>,
    progress_every: u64,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<Model> {
    let mut words = vec![
        "train".to_string(),
        "--out".to_string(),
        out.display().to_string(),
        "--quiet".to_string(),
    ];
    words.extend(cli_args(options)?);
    let Command::Train(args) = parse_cli(words)? else {
        return Err(wdrq_error("train: the CLI parsed another command"));
    };
    let every = progress_every.max(1);
    let stop = AtomicBool::new(false);
    let (tx, rx) = mpsc::channel::<TrainProgress>();
    // Only this thread receives; the mutex makes the receiver shareable with `detach`.
    let rx = Mutex::new(rx);
    let mut pending: Option<PyErr> = None;
    let result = std::thread::scope(|scope| {
        let worker = scope.spawn(|| {
            let mut hook = |p: &TrainProgress| {
                if p.step.is_multiple_of(every) || p.step == p.steps {
                    // The receiver only goes away once the run is over.
                    let _ = tx.send(*p);
                }
                if stop.load(Ordering::Relaxed) {
                    ControlFlow::Break(())
                } else {
                    ControlFlow::Continue(())
                }
            };
            let finished = run_with(&args, &mut hook);
            drop(tx);
            finished
        });
        loop {
            let next = py.detach(|| {
                rx.lock()
                    .map_err(|_| mpsc::RecvTimeoutError::Disconnected)?
                    .recv_timeout(SIGNAL_POLL)
            });
            let call = match next {
                Ok(p) => progress.as_ref().map(|f| call_progress(py, f, &p)),
                Err(mpsc::RecvTimeoutError::Timeout) => None,
                Err(mpsc::RecvTimeoutError::Disconnected) => break,
            };
            let failed = match call {
                Some(Err(e)) => Some(e),
                _ => py.check_signals().err(),
            };
            if let Some(e) = failed {
                if pending.is_none() {
                    pending = Some(e);
                }
                stop.store(true, Ordering::Relaxed);
            }
        }
        worker.join()
    });
    let finished = result.map_err(|_| wdrq_error("train: the training thread panicked"))?;
    if let Some(e) = pending {
        // The run stopped on our request and kept its checkpoint; say where.
        let ckpt = side_file(&out, "ckpt");
        if ckpt.exists() {
            e.add_note(
                py,
                format!(
                    "wdrq: training stopped; checkpoint kept at {} (resume=True continues it)",
                    ckpt.display()
                ),
            )?;
        }
        return Err(e);
    }
    finished.map_err(wdrq_error)?;
    Model::new(
        std::fs::read(&out).map_err(|e| wdrq_error(format!("{}: {e}", out.display())))?,
        Some(out),
    )
}

/// Calls `f(progress_dict)`.
fn call_progress(py: Python<'_>, f: &Py<PyAny>, p: &TrainProgress) -> PyResult<()> {
    let d = PyDict::new(py);
    d.set_item("step", p.step)?;
    d.set_item("steps", p.steps)?;
    d.set_item("goal_rate", p.goal_rate)?;
    f.call1(py, (d,))?;
    Ok(())
}
