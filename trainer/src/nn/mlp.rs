//! Dense ReLU MLP with a plain or dueling Q head: training forward/backward and fast
//! tiled inference for very large batches.

use super::{check_len, gemm, NnError};
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

/// The paper's architecture: 8 state inputs, two hidden layers of 150, 9 Q outputs.
pub const DEFAULT_SIZES: [usize; 4] = policy_core::network::ARCH;

/// Rows per inference tile: 256 rows of 150-wide activations (150 KiB per buffer) keep
/// both ping-pong buffers in a 512 KiB L2 while amortising the GEMM packing of the weights.
pub const TILE_ROWS: usize = 256;

/// One dense layer `y = W x + b`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// Weights, `outputs x inputs` row-major.
    pub w: Vec<f32>,
    /// Biases, one per output.
    pub b: Vec<f32>,
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
}

/// How the last layer's outputs become Q-values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Head {
    /// Q = last layer output.
    Plain,
    /// Last layer outputs (V, A_1..A_n); Q_k = V + A_k - mean(A).
    Dueling,
}

/// A dense MLP: ReLU on hidden layers, identity on the output layer.
///
/// Deserialising checks the structure (the same checks as every forward pass), so a network read from a
/// checkpoint has layers whose buffers match their widths and chain (the checkpoint fuzzer
/// found a body with no layers that panicked in the first Lipschitz estimate).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MlpUnchecked")]
pub struct Mlp {
    /// Layers from input to output.
    pub layers: Vec<Layer>,
    /// Interpretation of the last layer.
    pub head: Head,
}

/// The serialised form of [`Mlp`], before its structure is checked.
#[derive(Deserialize)]
struct MlpUnchecked {
    layers: Vec<Layer>,
    head: Head,
}

impl TryFrom<MlpUnchecked> for Mlp {
    type Error = NnError;

    fn try_from(m: MlpUnchecked) -> Result<Self, NnError> {
        let net = Mlp {
            layers: m.layers,
            head: m.head,
        };
        net.check_shapes()?;
        Ok(net)
    }
}

/// Activations kept by [`Mlp::forward`] for [`Mlp::backward`]; reused across calls.
#[derive(Clone, Debug, Default)]
pub struct Workspace {
    pub(super) rows: usize,
    pub(super) arch: Vec<usize>,
    pub(super) acts: Vec<Vec<f32>>,
    pub(super) q: Vec<f32>,
    pub(super) delta: Vec<f32>,
    pub(super) delta_prev: Vec<f32>,
}

impl Workspace {
    /// An empty workspace; buffers grow on first use and are then reused.
    pub fn new() -> Self {
        Self::default()
    }

    /// Q-values (`rows x actions`) of the last forward pass.
    pub fn q(&self) -> &[f32] {
        &self.q
    }

    /// Number of rows of the last forward pass.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// Scratch buffers for tiled inference ([`Mlp::forward_batch`], [`Mlp::max_q_tiles`]).
#[derive(Clone, Debug, Default)]
pub struct TileScratch {
    a: Vec<f32>,
    b: Vec<f32>,
}

impl TileScratch {
    /// Empty scratch; grows to `TILE_ROWS x widest layer` on first use.
    pub fn new() -> Self {
        Self::default()
    }

    fn ensure(&mut self, net: &Mlp) {
        let w = net.max_width() * TILE_ROWS;
        if self.a.len() < w {
            self.a.resize(w, 0.0);
            self.b.resize(w, 0.0);
        }
    }
}

thread_local! {
    // One scratch per rayon worker, kept alive with the thread, so the parallel paths
    // allocate only on each worker's first call.
    static TL_SCRATCH: RefCell<TileScratch> = RefCell::new(TileScratch::new());
}

/// `out[r x l.outputs] = act(input[r x l.inputs] W^T + b)`.
pub(super) fn layer_apply(l: &Layer, input: &[f32], r: usize, out: &mut [f32], relu: bool) {
    let (ni, no) = (l.inputs, l.outputs);
    if r == 1 {
        // Single-row inference (acting): sgemm would re-pack all of W for one row, costing
        // more than the product; nalgebra's matrix-vector kernel reads W in place. W's
        // row-major storage is W^T in column-major, so y = (W^T)^T x.
        let wt = nalgebra::DMatrixView::from_slice(&l.w, ni, no);
        let x = nalgebra::DVectorView::from_slice(&input[..ni], ni);
        let mut y = nalgebra::DVectorViewMut::from_slice(&mut out[..no], no);
        y.gemv_tr(1.0, &wt, &x, 0.0);
    } else {
        // W is outputs x inputs row-major, so W^T (inputs x outputs) has strides (1, inputs).
        gemm(
            (r, ni, no),
            1.0,
            (input, ni, 1),
            (&l.w, 1, ni),
            0.0,
            (out, no, 1),
        );
    }
    add_bias(&mut out[..r * no], &l.b, relu);
}

super::avx_dispatched! {
    /// `z = act(z + b)` for every row `z` of `out` (rows as wide as `b`).
    fn add_bias(out: &mut [f32], b: &[f32], relu: bool) {
        for row in out.chunks_exact_mut(b.len().max(1)) {
            if relu {
                for (z, &b) in row.iter_mut().zip(b) {
                    *z = (*z + b).max(0.0);
                }
            } else {
                for (z, &b) in row.iter_mut().zip(b) {
                    *z += b;
                }
            }
        }
    }
}

/// Dueling combination of one row: `q_k = v + a_k - mean(a)`.
#[inline]
fn dueling_row(raw: &[f32], q: &mut [f32]) {
    let (v, adv) = (raw[0], &raw[1..]);
    let mean = adv.iter().sum::<f32>() / adv.len() as f32;
    for (qk, &ak) in q.iter_mut().zip(adv) {
        *qk = v + ak - mean;
    }
}

fn uniform_vec(rng: &mut Xoshiro256PlusPlus, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..=bound)).collect()
}

impl Mlp {
    /// A new network with layer widths `sizes = [inputs, hidden.., actions]`, seeded init.
    ///
    /// Weights are He/Kaiming-uniform, `U(-sqrt(6/fan_in), +sqrt(6/fan_in))` (the ReLU
    /// gain); biases are `U(-1/sqrt(fan_in), +1/sqrt(fan_in))` as in PyTorch's `Linear`.
    /// For [`Head::Dueling`] the last layer gets `1 + actions` outputs.
    pub fn new(sizes: &[usize], head: Head, seed: u64) -> Result<Self, NnError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(NnError::Architecture(format!(
                "need >= 2 non-zero layer sizes, got {sizes:?}"
            )));
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let last = sizes.len() - 2;
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, win)| {
                let inputs = win[0];
                let outputs = if i == last && head == Head::Dueling {
                    win[1] + 1
                } else {
                    win[1]
                };
                let fan_in = inputs as f32;
                let w = uniform_vec(&mut rng, inputs * outputs, (6.0 / fan_in).sqrt());
                let b = uniform_vec(&mut rng, outputs, 1.0 / fan_in.sqrt());
                Layer {
                    w,
                    b,
                    inputs,
                    outputs,
                }
            })
            .collect();
        let net = Mlp { layers, head };
        net.validate()?;
        Ok(net)
    }

    /// The paper's 8-150-150-9 network with the given head.
    pub fn default_arch(head: Head, seed: u64) -> Self {
        // DEFAULT_SIZES is valid by construction, so this cannot fail.
        Self::new(&DEFAULT_SIZES, head, seed).unwrap_or_else(|_| unreachable!())
    }

    /// Checks shapes and finiteness (use after deserialising a checkpoint).
    pub fn validate(&self) -> Result<(), NnError> {
        self.check_shapes()?;
        for (i, l) in self.layers.iter().enumerate() {
            if !l.w.iter().chain(&l.b).all(|x| x.is_finite()) {
                return Err(NnError::Architecture(format!(
                    "layer {i} has non-finite parameters"
                )));
            }
        }
        Ok(())
    }

    /// The O(layers) structural part of [`Mlp::validate`], run by every pass so that a
    /// hand-edited or corrupt net yields an error instead of an out-of-bounds panic.
    pub(crate) fn check_shapes(&self) -> Result<(), NnError> {
        let arch = |m: String| Err(NnError::Architecture(m));
        if self.layers.is_empty() {
            return arch("no layers".into());
        }
        for (i, l) in self.layers.iter().enumerate() {
            if l.inputs == 0 || l.outputs == 0 {
                return arch(format!("layer {i} has a zero width"));
            }
            if l.inputs.checked_mul(l.outputs) != Some(l.w.len()) || l.b.len() != l.outputs {
                return arch(format!("layer {i} buffers do not match its widths"));
            }
            if i > 0 && self.layers[i - 1].outputs != l.inputs {
                return arch(format!("layer {i} input width does not chain"));
            }
        }
        if self.head == Head::Dueling && self.out_width() < 2 {
            return arch("dueling head needs >= 2 outputs".into());
        }
        Ok(())
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.layers.first().map_or(0, |l| l.inputs)
    }

    /// Number of Q-values (actions) per row.
    pub fn actions(&self) -> usize {
        match self.head {
            Head::Plain => self.out_width(),
            Head::Dueling => self.out_width().saturating_sub(1),
        }
    }

    /// Total number of trainable parameters.
    pub fn num_params(&self) -> usize {
        self.layers.iter().map(|l| l.w.len() + l.b.len()).sum()
    }

    pub(super) fn out_width(&self) -> usize {
        self.layers.last().map_or(0, |l| l.outputs)
    }

    pub(super) fn max_width(&self) -> usize {
        self.layers.iter().map(|l| l.outputs).max().unwrap_or(0)
    }

    pub(super) fn arch_key(&self) -> impl Iterator<Item = usize> + '_ {
        std::iter::once(self.inputs()).chain(self.layers.iter().map(|l| l.outputs))
    }

    /// Copies all parameters from `other` (same architecture) without allocating.
    pub fn copy_params_from(&mut self, other: &Mlp) -> Result<(), NnError> {
        self.check_shapes()?;
        other.check_shapes()?;
        if self.head != other.head || !self.arch_key().eq(other.arch_key()) {
            return Err(NnError::Architecture("copy between different nets".into()));
        }
        for (d, s) in self.layers.iter_mut().zip(&other.layers) {
            d.w.copy_from_slice(&s.w);
            d.b.copy_from_slice(&s.b);
        }
        Ok(())
    }

    /// Training forward pass over `rows` inputs (`x` is `rows x inputs` row-major).
    ///
    /// Keeps activations in `ws` for [`Mlp::backward`] and returns the Q-values
    /// (`rows x actions`). Allocates only when `rows` exceeds every previous call.
    pub fn forward<'w>(
        &self,
        x: &[f32],
        rows: usize,
        ws: &'w mut Workspace,
    ) -> Result<&'w [f32], NnError> {
        self.check_shapes()?;
        check_len("forward input", rows * self.inputs(), x.len())?;
        if !ws.arch.iter().copied().eq(self.arch_key()) {
            ws.arch = self.arch_key().collect();
            ws.acts = vec![Vec::new(); self.layers.len() + 1];
        }
        ws.rows = rows;
        for (a, &w) in ws.acts.iter_mut().zip(&ws.arch) {
            a.resize(rows * w, 0.0);
        }
        ws.acts[0].copy_from_slice(x);
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            let (done, todo) = ws.acts.split_at_mut(i + 1);
            layer_apply(l, &done[i], rows, &mut todo[0], i + 1 < n);
        }
        let a = self.actions();
        ws.q.resize(rows * a, 0.0);
        let raw = &ws.acts[n];
        match self.head {
            Head::Plain => ws.q.copy_from_slice(raw),
            Head::Dueling => {
                for (r, q) in raw.chunks_exact(a + 1).zip(ws.q.chunks_exact_mut(a)) {
                    dueling_row(r, q);
                }
            }
        }
        Ok(&ws.q)
    }

    /// Runs one tile (`r <= TILE_ROWS` rows) and returns the raw last-layer output.
    fn tile_raw<'s>(&self, x: &[f32], r: usize, s: &'s mut TileScratch) -> &'s [f32] {
        let n = self.layers.len();
        for (i, l) in self.layers.iter().enumerate() {
            let relu = i + 1 < n;
            match i {
                0 => layer_apply(l, x, r, &mut s.a, relu),
                _ if i % 2 == 1 => layer_apply(l, &s.a, r, &mut s.b, relu),
                _ => layer_apply(l, &s.b, r, &mut s.a, relu),
            }
        }
        let buf = if n % 2 == 1 { &s.a } else { &s.b };
        &buf[..r * self.out_width()]
    }

    /// Q-values for one tile into `out` (`r x actions`).
    fn tile_q(&self, x: &[f32], r: usize, out: &mut [f32], s: &mut TileScratch) {
        let a = self.actions();
        let head = self.head;
        let raw = self.tile_raw(x, r, s);
        match head {
            Head::Plain => out.copy_from_slice(raw),
            Head::Dueling => {
                for (rr, q) in raw.chunks_exact(a + 1).zip(out.chunks_exact_mut(a)) {
                    dueling_row(rr, q);
                }
            }
        }
    }

    /// Per-row max over `actions` for one tile into `out` (`r` values).
    fn tile_max(
        &self,
        x: &[f32],
        r: usize,
        actions: &[usize],
        out: &mut [f32],
        s: &mut TileScratch,
    ) {
        let (a, w) = (self.actions(), self.out_width());
        let head = self.head;
        let raw = self.tile_raw(x, r, s);
        for (rr, o) in raw.chunks_exact(w).zip(out.iter_mut()) {
            let best = |vals: &[f32]| {
                actions
                    .iter()
                    .map(|&k| vals[k])
                    .fold(f32::NEG_INFINITY, f32::max)
            };
            *o = match head {
                Head::Plain => best(rr),
                // max_k (V + A_k - mean A) = V - mean A + max_k A_k.
                Head::Dueling => rr[0] - rr[1..].iter().sum::<f32>() / a as f32 + best(&rr[1..]),
            };
        }
    }

    fn check_batch(
        &self,
        x: &[f32],
        rows: usize,
        out_len: usize,
        per_row: usize,
    ) -> Result<(), NnError> {
        self.check_shapes()?;
        check_len("batch input", rows * self.inputs(), x.len())?;
        check_len("batch output", rows * per_row, out_len)
    }

    fn check_actions(&self, actions: &[usize]) -> Result<(), NnError> {
        if actions.is_empty() || actions.iter().any(|&k| k >= self.actions()) {
            return Err(NnError::Invalid(format!(
                "action subset {actions:?} must be non-empty and < {}",
                self.actions()
            )));
        }
        Ok(())
    }

    /// Inference-only Q-values for `rows` inputs into `out` (`rows x actions`), in tiles.
    pub fn forward_batch(
        &self,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
        scratch: &mut TileScratch,
    ) -> Result<(), NnError> {
        let a = self.actions();
        self.check_batch(x, rows, out.len(), a)?;
        scratch.ensure(self);
        let ni = self.inputs();
        for (xt, ot) in x.chunks(TILE_ROWS * ni).zip(out.chunks_mut(TILE_ROWS * a)) {
            self.tile_q(xt, xt.len() / ni, ot, scratch);
        }
        Ok(())
    }

    /// Per-row `max_{k in actions} Q(x, k)` into `out` (`rows` values), in tiles.
    ///
    /// `actions` selects the output indices (e.g. the 8 movement actions or all 9).
    pub fn max_q_tiles(
        &self,
        x: &[f32],
        rows: usize,
        actions: &[usize],
        out: &mut [f32],
        scratch: &mut TileScratch,
    ) -> Result<(), NnError> {
        self.check_batch(x, rows, out.len(), 1)?;
        self.check_actions(actions)?;
        scratch.ensure(self);
        let ni = self.inputs();
        for (xt, ot) in x.chunks(TILE_ROWS * ni).zip(out.chunks_mut(TILE_ROWS)) {
            self.tile_max(xt, xt.len() / ni, actions, ot, scratch);
        }
        Ok(())
    }

    /// [`Mlp::forward_batch`] with tiles spread over the rayon pool.
    pub fn par_forward_batch(
        &self,
        x: &[f32],
        rows: usize,
        out: &mut [f32],
    ) -> Result<(), NnError> {
        let a = self.actions();
        self.check_batch(x, rows, out.len(), a)?;
        let ni = self.inputs();
        x.par_chunks(TILE_ROWS * ni)
            .zip(out.par_chunks_mut(TILE_ROWS * a))
            .for_each(|(xt, ot)| {
                self.with_tl_scratch(|s| self.tile_q(xt, xt.len() / ni, ot, s));
            });
        Ok(())
    }

    /// [`Mlp::max_q_tiles`] with tiles spread over the rayon pool.
    pub fn par_max_q_tiles(
        &self,
        x: &[f32],
        rows: usize,
        actions: &[usize],
        out: &mut [f32],
    ) -> Result<(), NnError> {
        self.check_batch(x, rows, out.len(), 1)?;
        self.check_actions(actions)?;
        let ni = self.inputs();
        x.par_chunks(TILE_ROWS * ni)
            .zip(out.par_chunks_mut(TILE_ROWS))
            .for_each(|(xt, ot)| {
                self.with_tl_scratch(|s| self.tile_max(xt, xt.len() / ni, actions, ot, s));
            });
        Ok(())
    }

    fn with_tl_scratch(&self, f: impl FnOnce(&mut TileScratch)) {
        TL_SCRATCH.with(|cell| match cell.try_borrow_mut() {
            Ok(mut s) => {
                s.ensure(self);
                f(&mut s);
            }
            // Only reachable on re-entrant use from the same thread; fall back to a
            // private scratch rather than panic.
            Err(_) => {
                let mut s = TileScratch::new();
                s.ensure(self);
                f(&mut s);
            }
        });
    }

    /// An equivalent [`Head::Plain`] network (a Plain or invalid net is returned as a clone).
    ///
    /// Row k of the folded last layer is `w_v + w_k - mean_j w_j` (same for biases),
    /// computed in f64 and rounded once, so the fold adds at most one rounding per weight.
    pub fn fold_dueling(&self) -> Mlp {
        let mut layers = self.layers.clone();
        let last = match layers.pop() {
            // A structurally invalid net cannot be folded: return it unchanged, so the
            // caller's next call (or `layer_weights`) reports the error.
            Some(last) if self.head == Head::Dueling && self.check_shapes().is_ok() => last,
            _ => return self.clone(),
        };
        let (h, a) = (last.inputs, last.outputs - 1);
        // policy-core owns the fold (export and inference rely on it); it writes the folded
        // layer input-major, so transpose back to this crate's row-major layout.
        let mut w_in_major = vec![0.0f32; a * h];
        let mut b = vec![0.0f32; a];
        if !policy_core::mlp::fold_dueling(
            &last.w[..h],
            last.b[0],
            &last.w[h..],
            &last.b[1..],
            &mut w_in_major,
            &mut b,
        ) {
            return self.clone();
        }
        let mut w = vec![0.0f32; a * h];
        for c in 0..h {
            for k in 0..a {
                w[k * h + c] = w_in_major[c * a + k];
            }
        }
        layers.push(Layer {
            w,
            b,
            inputs: h,
            outputs: a,
        });
        Mlp {
            layers,
            head: Head::Plain,
        }
    }
}
