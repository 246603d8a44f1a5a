//! The backward pass of [`Mlp`]: parameter gradients and, for gradient checks and Lipschitz
//! probes, the gradient with respect to the input.

use super::mlp::{Head, Mlp, Workspace};
use super::{add_column_sums, check_len, gemm, Grads, NnError};

impl Mlp {
    /// Backward pass for the last [`Mlp::forward`]: adds dL/dθ to `grads`.
    ///
    /// `dq` is dL/dQ, `rows x actions`. `grads` is accumulated into (zero it first).
    pub fn backward(
        &self,
        ws: &mut Workspace,
        dq: &[f32],
        grads: &mut Grads,
    ) -> Result<(), NnError> {
        self.backward_full(ws, dq, Some(grads), None)
    }

    /// Backward pass with optional parameter gradients and optional input gradient.
    ///
    /// If `dx` is given it receives dL/dx (`rows x inputs`, overwritten).
    pub fn backward_full(
        &self,
        ws: &mut Workspace,
        dq: &[f32],
        mut grads: Option<&mut Grads>,
        mut dx: Option<&mut [f32]>,
    ) -> Result<(), NnError> {
        self.check_shapes()?;
        if !ws.arch.iter().copied().eq(self.arch_key()) {
            return Err(NnError::Invalid(
                "workspace was filled by another net".into(),
            ));
        }
        let rows = ws.rows;
        let a = self.actions();
        check_len("dL/dQ", rows * a, dq.len())?;
        if let Some(g) = grads.as_deref() {
            if !g.matches(self) {
                return Err(NnError::Invalid("grads shaped for another net".into()));
            }
        }
        if let Some(d) = dx.as_deref() {
            check_len("dL/dx", rows * self.inputs(), d.len())?;
        }
        let cap = rows * self.max_width().max(self.inputs());
        ws.delta.resize(cap, 0.0);
        ws.delta_prev.resize(cap, 0.0);
        let out = self.out_width();
        match self.head {
            Head::Plain => ws.delta[..rows * a].copy_from_slice(dq),
            Head::Dueling => {
                // dQ_k/dV = 1, dQ_k/dA_j = [k == j] - 1/n.
                for (d, g) in ws.delta.chunks_exact_mut(out).zip(dq.chunks_exact(a)) {
                    let s: f32 = g.iter().sum();
                    d[0] = s;
                    let mean = s / a as f32;
                    for (dj, &gj) in d[1..].iter_mut().zip(g) {
                        *dj = gj - mean;
                    }
                }
            }
        }
        for (li, l) in self.layers.iter().enumerate().rev() {
            let (ni, no) = (l.inputs, l.outputs);
            let input = &ws.acts[li];
            let delta = &ws.delta[..rows * no];
            if let Some(g) = grads.as_deref_mut() {
                let g = &mut g.layers[li];
                // dW (no x ni) += delta^T (no x rows) * input (rows x ni).
                gemm(
                    (no, rows, ni),
                    1.0,
                    (delta, 1, no),
                    (input, ni, 1),
                    1.0,
                    (&mut g.w, ni, 1),
                );
                add_column_sums(&mut g.b, delta);
            }
            if li == 0 && dx.is_none() {
                break;
            }
            // dH (rows x ni) = delta (rows x no) * W (no x ni).
            let prev = &mut ws.delta_prev[..rows * ni];
            gemm(
                (rows, no, ni),
                1.0,
                (delta, no, 1),
                (&l.w, ni, 1),
                0.0,
                (prev, ni, 1),
            );
            if li == 0 {
                if let Some(d) = dx.as_deref_mut() {
                    d.copy_from_slice(prev);
                }
                break;
            }
            relu_mask(prev, input);
            std::mem::swap(&mut ws.delta, &mut ws.delta_prev);
        }
        Ok(())
    }
}

super::avx_dispatched! {
    /// `ReLU'(z) = [h > 0]` applied to `prev`, with `h` the stored post-activation (0 at the
    /// kink). A select, not a conditional store, so that the loop vectorises (it was 18% of a
    /// DQN step).
    fn relu_mask(prev: &mut [f32], input: &[f32]) {
        for (p, &h) in prev.iter_mut().zip(input.iter()) {
            *p = if h <= 0.0 { 0.0 } else { *p };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::relu_mask;
    use crate::nn::{add_column_sums, test_wave};

    #[test]
    fn the_dispatched_backward_loops_are_bit_identical_to_plain_ones() {
        let (prev0, input) = (test_wave(1003, 0.0), test_wave(1003, 4.0));
        let plain: Vec<f32> = prev0
            .iter()
            .zip(&input)
            .map(|(&p, &h)| if h <= 0.0 { 0.0 } else { p })
            .collect();
        let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        each_copy!(relu_mask, f => {
            let mut masked = prev0.clone();
            f(&mut masked, &input);
            assert_eq!(bits(&masked), bits(&plain));
        });
        let mut masked = prev0.clone();
        relu_mask(&mut masked, &input);
        assert_eq!(bits(&masked), bits(&plain));

        let width = 17;
        let m = test_wave(59 * width, 2.0);
        let sums0 = test_wave(width, 7.0);
        let mut expected = sums0.clone();
        for row in m.chunks_exact(width) {
            for (e, &v) in expected.iter_mut().zip(row) {
                *e += v;
            }
        }
        each_copy!(add_column_sums, f => {
            let mut sums = sums0.clone();
            f(&mut sums, &m);
            assert_eq!(bits(&sums), bits(&expected));
        });
        let mut sums = sums0.clone();
        add_column_sums(&mut sums, &m);
        assert_eq!(bits(&sums), bits(&expected));
    }
}
