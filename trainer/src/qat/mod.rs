//! Quantization-aware fine-tuning: int8 integers searched to act like their float teacher.
//!
//! Post-training quantization (`policy_core::quantize`) fits each layer's integers to that
//! layer's float outputs. On a trained DQN that is not enough for the argmax: many states have
//! near-tied Q-values, and errors of a few output units flip them (`fixtures/README.md`). This
//! module starts from the quantizer's int8 model (an int16 output layer, if it has one, stays
//! as it is) and keeps every scale, multiplier and shift,
//! so the file format, the firmware kernels and the inference code are unchanged. Only the
//! integer weights and bias mantissas move, by a descent on the whole network's squared error
//! of the move Q-values *relative to their mean* (the argmax and the regret only see
//! differences), plus a small weight on the common mode and the null action's Q.
//!
//! Each round draws a batch, takes the straight-through gradient of the simulated integer net
//! (module `fake`) and its Gauss-Newton diagonal, ranks the one-step moves of single integers by
//! their predicted gain (`|g| - h/2`), and applies the best `k` of them, halving the set until
//! the exact loss on that batch falls (no move is kept otherwise; `k` is twice the last
//! accepted count). A gradient step means nothing for a single integer, but the gradient ranks
//! which ones to try. The teacher (the float policy) never changes. Every `eval_every` rounds
//! the integers are written to a real model and scored with the real integer inference on
//! held-out validation states; the best checkpoint is returned, so the result never agrees
//! less than the quantizer's own model on those states.
//!
//! Measured on the trained DQN fixture (`fixtures/README.md`): the largest gains are for int8
//! weights with 16-bit activations, whose error is all weight rounding; with 8-bit activations
//! most of the error is activation rounding, which no choice of weights removes.

mod fake;

use policy_core::actions::{policy_action, MOVE_ACTIONS};
use policy_core::fixed::{to_q16, FixedScheme, Int8};
use policy_core::model::{ModelError, ModelView, OwnedModel};
use policy_core::network::{HIDDEN, INPUTS, OUTPUTS};
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use std::fmt;

use crate::nn::Grads;
use fake::{integer_inputs, Student, Tape};

/// Rounds between recomputations of the curvature (slowly changing, and 60% of a round).
const CURVATURE_EVERY: usize = 8;

/// Largest number of moves tried in one round.
const MAX_MOVES: usize = 1 << 14;

/// Fine-tuning settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QatConfig {
    /// Search rounds.
    pub rounds: usize,
    /// States per round.
    pub batch: usize,
    /// Weight of the common mode and the null action against the move differences.
    pub common_weight: f32,
    /// Rounds between validation checkpoints.
    pub eval_every: usize,
    /// Seed of the batch draws.
    pub seed: u64,
}

impl Default for QatConfig {
    fn default() -> Self {
        Self {
            rounds: 2000,
            batch: 4096,
            common_weight: 0.1,
            eval_every: 100,
            seed: 1,
        }
    }
}

/// Why fine-tuning cannot run.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum QatError {
    /// No training or validation states, or an empty batch.
    Empty(&'static str),
    /// The teacher is not a float model of the 8-150-150-9 shape.
    Teacher(ModelError),
    /// The student is not an int8-weight model of that shape.
    Student(ModelError),
    /// The student was not quantized from this teacher.
    Mismatch(&'static str),
    /// A tuned model failed to encode (an internal limit, reported rather than hidden).
    Encode(ModelError),
}

impl fmt::Display for QatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Empty(what) => write!(f, "fine-tuning needs {what}"),
            Self::Teacher(e) => write!(f, "teacher model: {e}"),
            Self::Student(e) => write!(f, "student model: {e}"),
            Self::Mismatch(what) => {
                write!(
                    f,
                    "student was not quantized from this teacher: {what} differs"
                )
            }
            Self::Encode(e) => write!(f, "tuned model: {e}"),
        }
    }
}

impl std::error::Error for QatError {}

/// Argmax agreement and regret of an integer model against the teacher on some states.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Agreement {
    /// Fraction of states where both pick the same move.
    pub agreement: f64,
    /// Mean teacher-Q regret of the integer model's move.
    pub mean_regret: f64,
    /// Mean |dQ| over all outputs.
    pub mean_abs_dq: f64,
}

/// What fine-tuning did.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct QatReport {
    /// Validation score of the quantizer's model.
    pub before: Agreement,
    /// Validation score of the returned model.
    pub after: Agreement,
    /// Round of the returned checkpoint (0: the quantizer's model was best).
    pub best_round: usize,
    /// Integer weights that differ from the quantizer's.
    pub weights_changed: usize,
    /// Training states.
    pub train_states: usize,
    /// Validation states.
    pub validation_states: usize,
}

/// Teacher Q-values and integer inputs of a set of states.
struct Data {
    /// Integer input activations, `n x 8`.
    x: Vec<f32>,
    /// Teacher Q-values, `n x 9`.
    t: Vec<f32>,
    /// Raw states (for the real integer inference).
    raw: Vec<[f32; 8]>,
}

fn data(
    teacher: &ModelView<'_>,
    student: &ModelView<'_>,
    states: &[[f32; 8]],
) -> Result<Data, QatError> {
    let f = teacher
        .f32_mlp::<INPUTS, HIDDEN, HIDDEN, OUTPUTS>()
        .map_err(QatError::Teacher)?;
    let x = integer_inputs(&student.int8_network().map_err(QatError::Student)?, states);
    let t: Vec<f32> = states
        .par_iter()
        .flat_map_iter(|st| f.q_values(st))
        .collect();
    Ok(Data {
        x,
        t,
        raw: states.to_vec(),
    })
}

/// Scores `bytes` (an int8 model) with the real integer inference.
fn score(bytes: &[u8], d: &Data) -> Result<Agreement, QatError> {
    let view = ModelView::from_bytes(bytes).map_err(QatError::Encode)?;
    let net = view
        .int8_network::<INPUTS, HIDDEN, HIDDEN, OUTPUTS>()
        .map_err(QatError::Encode)?;
    let scale = view.header().scales.output;
    let per_state: Vec<(bool, f64, f64)> = d
        .raw
        .par_iter()
        .zip(d.t.par_chunks_exact(9))
        .map(|(s, t)| {
            let q = net.q_values(&s.map(to_q16)).q.map(|v| v as f32 * scale);
            let (a_t, a_q) = (policy_action(t, false), policy_action(&q, false));
            let dq: f64 = q.iter().zip(t).map(|(a, b)| f64::from((a - b).abs())).sum();
            (a_t == a_q, f64::from(t[a_t] - t[a_q]), dq / 9.0)
        })
        .collect();
    // Summed in order, so the score (and the checkpoint choice) is the same on every run.
    let n = per_state.len().max(1) as f64;
    let agree = per_state.iter().filter(|p| p.0).count() as f64;
    Ok(Agreement {
        agreement: agree / n,
        mean_regret: per_state.iter().map(|p| p.1).sum::<f64>() / n,
        mean_abs_dq: per_state.iter().map(|p| p.2).sum::<f64>() / n,
    })
}

/// `student` with the integers of `s` in place of its weights and bias mantissas.
fn write_model(student: &ModelView<'_>, s: &Student) -> OwnedModel {
    let mut model = OwnedModel::from_view(student);
    for ((blobs, p), c) in model.layers.iter_mut().zip(&s.params.layers).zip(&s.layers) {
        if c.frozen_bias.is_some() {
            continue;
        }
        blobs[0] = p.w.iter().map(|&v| v as i8 as u8).collect();
        // The mantissas change, the layer's exponent byte (last) stays.
        let exponent = blobs[1][blobs[1].len() - 1];
        blobs[1] = p.b.iter().flat_map(|&m| (m as i16).to_le_bytes()).collect();
        blobs[1].push(exponent);
    }
    model
}

/// The batch loss (mean over rows) and, into `dq`, its gradient `dL/dq` (`rows x 9`).
///
/// A hinge asking the teacher's move to lead by a margin was tried on top and did not help
/// (int8 weights, 16-bit activations, 2500 rounds: 97.25% validation agreement at weight 1 and
/// 95.6% at weight 20, against 97.29% without).
fn loss(q: &[f32], t: &[f32], c: &QatConfig, dq: &mut Vec<f32>) -> f64 {
    dq.clear();
    dq.resize(q.len(), 0.0);
    let rows = (q.len() / 9).max(1) as f32;
    let moves = MOVE_ACTIONS as f32;
    let mut total = 0.0f64;
    for ((qr, tr), dr) in q
        .chunks_exact(9)
        .zip(t.chunks_exact(9))
        .zip(dq.chunks_exact_mut(9))
    {
        let e: [f32; 9] = core::array::from_fn(|a| qr[a] - tr[a]);
        let mean = e[..MOVE_ACTIONS].iter().sum::<f32>() / moves;
        let mut l = 0.0f32;
        for a in 0..MOVE_ACTIONS {
            let d = e[a] - mean;
            l += d * d / moves;
            dr[a] = 2.0 * d / moves;
        }
        // The common mode: its gradient spreads evenly over the moves.
        l += c.common_weight * (mean * mean + e[8] * e[8]);
        for d in &mut dr[..MOVE_ACTIONS] {
            *d += 2.0 * c.common_weight * mean / moves;
        }
        dr[8] = 2.0 * c.common_weight * e[8];
        total += f64::from(l);
        dr.iter_mut().for_each(|d| *d /= rows);
    }
    total / f64::from(rows)
}

/// One candidate move: an integer of `layer` (`index` into its weights, or a bias mantissa
/// when `bias`), changed by `step`, with the loss decrease `gain` predicted to second order.
#[derive(Debug, Clone, Copy)]
struct Move {
    layer: usize,
    bias: bool,
    index: usize,
    step: f32,
    gain: f32,
}

/// The moves whose predicted gain `|g| step - h step^2 / 2` is positive, best first, at most `k`.
fn best_moves(s: &Student, g: &Grads, h: &Grads, k: usize, bias_steps: &[f32; 3]) -> Vec<Move> {
    let wmax = Int8::WEIGHT_MAX as f32;
    let mut moves = Vec::new();
    let layers = s
        .params
        .layers
        .iter()
        .zip(&g.layers)
        .zip(&h.layers)
        .zip(&s.layers);
    for (layer, (((p, gl), hl), c)) in layers.enumerate() {
        if c.frozen_bias.is_some() {
            continue;
        }
        for (index, ((&w, &gw), &hw)) in p.w.iter().zip(&gl.w).zip(&hl.w).enumerate() {
            let step = -gw.signum();
            let gain = gw.abs() - 0.5 * hw;
            if gain > 0.0 && (w + step).abs() <= wmax {
                moves.push(Move {
                    layer,
                    bias: false,
                    index,
                    step,
                    gain,
                });
            }
        }
        for (index, ((&m, &gb), &hb)) in p.b.iter().zip(&gl.b).zip(&hl.b).enumerate() {
            // The Newton step, rounded, at most `bias_steps` mantissa units.
            let newton = if hb > 0.0 {
                (gb.abs() / hb).round()
            } else {
                bias_steps[layer]
            };
            let size = newton.min(bias_steps[layer]);
            let step = -gb.signum() * size;
            let gain = gb.abs() * size - 0.5 * hb * size * size;
            if size >= 1.0 && gain > 0.0 && (m + step).abs() <= c.bias_mantissa_max {
                moves.push(Move {
                    layer,
                    bias: true,
                    index,
                    step,
                    gain,
                });
            }
        }
    }
    if k < moves.len() {
        moves.select_nth_unstable_by(k, |a, b| b.gain.total_cmp(&a.gain));
        moves.truncate(k);
    }
    moves.sort_unstable_by(|a, b| b.gain.total_cmp(&a.gain));
    moves
}

fn apply(s: &mut Student, moves: &[Move], sign: f32) {
    for m in moves {
        let l = &mut s.params.layers[m.layer];
        let v = if m.bias {
            &mut l.b[m.index]
        } else {
            &mut l.w[m.index]
        };
        *v += sign * m.step;
    }
}

/// Fine-tunes the int8 `student` (quantized from `teacher`) on `train` states, choosing the
/// checkpoint by agreement on `validation` states. `progress` sees each checkpoint's score.
pub fn fine_tune(
    teacher: &ModelView<'_>,
    student: &ModelView<'_>,
    train: &[[f32; 8]],
    validation: &[[f32; 8]],
    config: &QatConfig,
    mut progress: impl FnMut(usize, &Agreement),
) -> Result<(OwnedModel, QatReport), QatError> {
    if train.is_empty() {
        return Err(QatError::Empty("training states"));
    }
    if validation.is_empty() {
        return Err(QatError::Empty("validation states"));
    }
    if config.batch == 0 {
        return Err(QatError::Empty("a batch of at least one state"));
    }
    let (th, sh) = (teacher.header(), student.header());
    if th.arch != sh.arch {
        return Err(QatError::Mismatch("the architecture"));
    }
    if th.norm_offset != sh.norm_offset {
        return Err(QatError::Mismatch("the input normalisation"));
    }
    let train_data = data(teacher, student, train)?;
    let val = data(teacher, student, validation)?;
    let mut report = QatReport {
        train_states: train.len(),
        validation_states: validation.len(),
        ..QatReport::default()
    };
    let mut s = Student::from_view(student).map_err(QatError::Student)?;
    let original = s.params.clone();
    // A bias step worth about one weight step: the layer's mean input activation.
    let mut tape = Tape::default();
    let rows = train.len().min(4096);
    s.forward(&train_data.x[..rows * 8], rows, &mut tape);
    let means = tape.input_means();
    let bias_steps: [f32; 3] =
        core::array::from_fn(|k| (means[k] / s.layers[k].bias_grid).round().max(1.0));

    let mut best_bytes = OwnedModel::from_view(student)
        .encode()
        .map_err(QatError::Encode)?;
    report.before = score(&best_bytes, &val)?;
    report.after = report.before;
    progress(0, &report.before);
    let mut grads = Grads::zeros_like(&s.params);
    let mut hess = Grads::zeros_like(&s.params);
    // The loss's curvature per output (its squared-error part, mean over rows).
    let curv: Vec<f32> = (0..9)
        .map(|a| {
            if a < MOVE_ACTIONS {
                2.0 / MOVE_ACTIONS as f32
            } else {
                2.0 * config.common_weight
            }
        })
        .collect();
    let mut rng = rand::rngs::StdRng::seed_from_u64(config.seed);
    let (mut xb, mut tb, mut dq) = (Vec::new(), Vec::new(), Vec::new());
    let mut k = 64usize;
    for round in 1..=config.rounds {
        xb.clear();
        tb.clear();
        for _ in 0..config.batch {
            let i = rng.random_range(0..train.len());
            xb.extend_from_slice(&train_data.x[i * 8..i * 8 + 8]);
            tb.extend_from_slice(&train_data.t[i * 9..i * 9 + 9]);
        }
        s.forward(&xb, config.batch, &mut tape);
        let before = loss(&tape.q, &tb, config, &mut dq);
        s.backward(&tape, &dq, &mut grads);
        if round % CURVATURE_EVERY == 1 {
            s.curvature(&tape, &curv, &mut hess);
        }
        let mut moves = best_moves(&s, &grads, &hess, k, &bias_steps);
        // Back off along the ranked moves until the exact batch loss falls.
        let mut accepted = 0;
        while !moves.is_empty() {
            apply(&mut s, &moves, 1.0);
            s.forward(&xb, config.batch, &mut tape);
            if loss(&tape.q, &tb, config, &mut dq) < before {
                accepted = moves.len();
                break;
            }
            apply(&mut s, &moves, -1.0);
            moves.truncate(moves.len() / 2);
        }
        k = (2 * accepted).clamp(1, MAX_MOVES);
        if round % config.eval_every.max(1) == 0 || round == config.rounds {
            let bytes = write_model(student, &s)
                .encode()
                .map_err(QatError::Encode)?;
            let a = score(&bytes, &val)?;
            progress(round, &a);
            let better = a.agreement > report.after.agreement
                || (a.agreement == report.after.agreement
                    && a.mean_regret < report.after.mean_regret);
            if better {
                report.after = a;
                report.best_round = round;
                best_bytes = bytes;
            }
        }
    }
    let best = ModelView::from_bytes(&best_bytes).map_err(QatError::Encode)?;
    let chosen = Student::from_view(&best).map_err(QatError::Encode)?.params;
    report.weights_changed = chosen
        .layers
        .iter()
        .zip(&original.layers)
        .map(|(a, b)| a.w.iter().zip(&b.w).filter(|(x, y)| x != y).count())
        .sum();
    Ok((OwnedModel::from_view(&best), report))
}
