//! Upper bounds on the Lipschitz constants `K_a` of each network output `Q(., a)` (l2
//! norm on the inputs, optionally only over a subset of input columns), as needed by the
//! DRDQN target's penalty `eps * (gamma * max_a K_a + L_r)`.
//!
//! The estimators take plain weight matrices ([`LayerWeights`]) so they do not depend on
//! the training network's internals; biases never affect these bounds. Restricting to
//! input columns `P` (e.g. the two robot-position columns, the only inputs the process
//! noise moves) is exact: with the other inputs fixed, the network is a function of the
//! selected coordinates whose first layer is `W1 P` and whose bias absorbs the rest.

pub mod lipsdp;
pub mod naive;

use crate::nn::{Head, Mlp, NnError, Workspace};
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// One layer's weight matrix, `rows x cols` row-major (rows = outputs, cols = inputs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LayerWeights<'a> {
    /// Row-major weights.
    pub w: &'a [f32],
    /// Number of outputs.
    pub rows: usize,
    /// Number of inputs.
    pub cols: usize,
}

// The estimators' view of a trainer network, kept here so that `nn` knows nothing of them.
impl Mlp {
    /// Borrowed weight matrices for the Lipschitz estimators (Plain nets only).
    pub fn layer_weights(&self) -> Result<Vec<LayerWeights<'_>>, NnError> {
        if self.head != Head::Plain {
            return Err(NnError::Invalid(
                "fold a dueling net before layer_weights".into(),
            ));
        }
        self.check_shapes()?;
        Ok(self
            .layers
            .iter()
            .map(|l| LayerWeights {
                w: &l.w,
                rows: l.outputs,
                cols: l.inputs,
            })
            .collect())
    }
}

impl LayerWeights<'_> {
    /// The matrix in f64 (all bound computations run in f64).
    pub fn to_matrix(&self) -> DMatrix<f64> {
        DMatrix::from_fn(self.rows, self.cols, |i, j| {
            f64::from(self.w[i * self.cols + j])
        })
    }
}

/// Which Lipschitz estimator to use (CLI names `naive`, `naive-position`, `lipsdp-layer`).
///
/// Serde uses the same names as the CLI.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
pub enum LipschitzMethod {
    /// `||W_L[a,:]|| * prod ||W_l||` over all inputs.
    #[serde(rename = "naive")]
    #[value(name = "naive")]
    Naive,
    /// As `Naive` but with the first layer restricted to the position columns.
    #[serde(rename = "naive-position")]
    #[value(name = "naive-position")]
    NaivePosition,
    /// LipSDP (Fazlyab et al. 2019) with one multiplier per hidden layer, position columns.
    #[serde(rename = "lipsdp-layer")]
    #[value(name = "lipsdp-layer")]
    LipSdpLayer,
}

impl LipschitzMethod {
    /// All methods, in CLI order.
    pub const ALL: [LipschitzMethod; 3] = [Self::Naive, Self::NaivePosition, Self::LipSdpLayer];

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Naive => "naive",
            Self::NaivePosition => "naive-position",
            Self::LipSdpLayer => "lipsdp-layer",
        }
    }
}

impl fmt::Display for LipschitzMethod {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LipschitzMethod {
    type Err = LipschitzError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                LipschitzError::Invalid(format!(
                    "unknown Lipschitz method {s:?} (expected naive, naive-position or lipsdp-layer)"
                ))
            })
    }
}

/// Errors from the Lipschitz estimators.
#[derive(Clone, Debug, PartialEq)]
pub enum LipschitzError {
    /// Inconsistent shapes, bad column indices, non-finite weights, bad method name.
    Invalid(String),
    /// The network shape is not supported by the chosen method.
    Unsupported(String),
}

impl fmt::Display for LipschitzError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LipschitzError::Invalid(m) => write!(f, "invalid Lipschitz input: {m}"),
            LipschitzError::Unsupported(m) => write!(f, "unsupported by this method: {m}"),
        }
    }
}

impl std::error::Error for LipschitzError {}

/// Per-action Lipschitz bounds and their maximum.
#[derive(Clone, Debug, PartialEq)]
pub struct LipschitzReport {
    /// The estimator that produced the numbers.
    pub method: LipschitzMethod,
    /// `K_a` for every output `a`.
    pub per_action: Vec<f64>,
    /// `max_a K_a`.
    pub max: f64,
    /// Outputs where LipSDP's solution could not be verified and the (still valid)
    /// position-restricted naive bound was reported instead. Empty in normal operation.
    pub fallback_actions: Vec<usize>,
}

impl LipschitzReport {
    fn new(method: LipschitzMethod, per_action: Vec<f64>, fallback_actions: Vec<usize>) -> Self {
        let max = per_action.iter().copied().fold(0.0, f64::max);
        LipschitzReport {
            method,
            per_action,
            max,
            fallback_actions,
        }
    }

    /// `max_{a in actions} K_a` (e.g. over the 8 movement actions); `None` if an index
    /// is out of range or `actions` is empty.
    pub fn max_over(&self, actions: &[usize]) -> Option<f64> {
        if actions.is_empty() {
            return None;
        }
        actions
            .iter()
            .map(|&a| self.per_action.get(a).copied())
            .try_fold(0.0, |m, k| k.map(|k| f64::max(m, k)))
    }
}

/// Checks that the layers chain, fit their buffers and are finite.
pub(crate) fn validate(layers: &[LayerWeights<'_>]) -> Result<(), LipschitzError> {
    let bad = |m: String| Err(LipschitzError::Invalid(m));
    if layers.is_empty() {
        return bad("no layers".into());
    }
    for (i, l) in layers.iter().enumerate() {
        if l.rows == 0 || l.cols == 0 || l.w.len() != l.rows * l.cols {
            return bad(format!(
                "layer {i}: {} values for {}x{}",
                l.w.len(),
                l.rows,
                l.cols
            ));
        }
        if i > 0 && layers[i - 1].rows != l.cols {
            return bad(format!("layer {i} does not chain onto layer {}", i - 1));
        }
        if !l.w.iter().all(|x| x.is_finite()) {
            return bad(format!("layer {i} has non-finite weights"));
        }
    }
    Ok(())
}

/// Resolves `cols` (empty = all `n` inputs), rejecting out-of-range or repeated indices.
pub(crate) fn resolve_cols(cols: &[usize], n: usize) -> Result<Vec<usize>, LipschitzError> {
    if cols.is_empty() {
        return Ok((0..n).collect());
    }
    let mut seen = vec![false; n];
    for &c in cols {
        if c >= n || std::mem::replace(&mut seen[c], true) {
            return Err(LipschitzError::Invalid(format!(
                "input columns {cols:?} must be distinct and < {n}"
            )));
        }
    }
    Ok(cols.to_vec())
}

/// The first layer restricted to input columns `cols`, in f64.
pub(crate) fn first_layer_cols(l: &LayerWeights<'_>, cols: &[usize]) -> DMatrix<f64> {
    DMatrix::from_fn(l.rows, cols.len(), |i, j| {
        f64::from(l.w[i * l.cols + cols[j]])
    })
}

/// Per-action Lipschitz upper bounds of the network with weights `layers`.
///
/// `position_cols` selects the input columns for `NaivePosition` and `LipSdpLayer`
/// (empty = all inputs); `Naive` always uses all inputs.
pub fn estimate(
    method: LipschitzMethod,
    layers: &[LayerWeights<'_>],
    position_cols: &[usize],
) -> Result<LipschitzReport, LipschitzError> {
    validate(layers)?;
    let cols = resolve_cols(position_cols, layers[0].cols)?;
    match method {
        LipschitzMethod::Naive => {
            let all: Vec<usize> = (0..layers[0].cols).collect();
            Ok(LipschitzReport::new(
                method,
                naive::per_action(layers, &all),
                vec![],
            ))
        }
        LipschitzMethod::NaivePosition => Ok(LipschitzReport::new(
            method,
            naive::per_action(layers, &cols),
            vec![],
        )),
        LipschitzMethod::LipSdpLayer => {
            let sol = lipsdp::lipsdp_layer(layers, &cols)?;
            Ok(LipschitzReport::new(
                method,
                sol.per_action,
                sol.fallback_actions,
            ))
        }
    }
}

/// Largest gradient norm of each output w.r.t. input columns `cols` (empty = all) over
/// the `samples` (row-major, `net.inputs()` wide): a LOWER bound on each `K_a`.
///
/// A dueling net is folded first (the fold is exact up to one rounding per weight).
pub fn sampled_gradient_lower_bound(
    net: &Mlp,
    samples: &[f32],
    cols: &[usize],
) -> Result<Vec<f64>, LipschitzError> {
    let inv = |m: String| LipschitzError::Invalid(m);
    net.validate().map_err(|e| inv(e.to_string()))?;
    let folded;
    let net = if net.head == Head::Dueling {
        folded = net.fold_dueling();
        &folded
    } else {
        net
    };
    let (ni, na) = (net.inputs(), net.actions());
    if samples.is_empty() || !samples.chunks_exact(ni).remainder().is_empty() {
        return Err(inv(format!(
            "{} sample values is not a multiple of {ni}",
            samples.len()
        )));
    }
    let cols = resolve_cols(cols, ni)?;
    let mut best = vec![0.0f64; na];
    let mut ws = Workspace::new();
    const CHUNK: usize = 256;
    let mut dq = vec![0.0f32; CHUNK * na];
    let mut dx = vec![0.0f32; CHUNK * ni];
    for chunk in samples.chunks(CHUNK * ni) {
        let rows = chunk.len() / ni;
        net.forward(chunk, rows, &mut ws)
            .map_err(|e| inv(e.to_string()))?;
        for (a, best_a) in best.iter_mut().enumerate() {
            let dq = &mut dq[..rows * na];
            dq.fill(0.0);
            dq.iter_mut().skip(a).step_by(na).for_each(|g| *g = 1.0);
            let dx = &mut dx[..rows * ni];
            net.backward_full(&mut ws, dq, None, Some(dx))
                .map_err(|e| inv(e.to_string()))?;
            for row in dx.chunks_exact(ni) {
                let n2: f64 = cols.iter().map(|&c| f64::from(row[c]).powi(2)).sum();
                *best_a = best_a.max(n2.sqrt());
            }
        }
    }
    Ok(best)
}
