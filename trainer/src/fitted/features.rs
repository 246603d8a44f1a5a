//! Linear input features the fitted-Q network is trained on, and their fold into the first
//! layer so the exported file is the plain network on policy-core's normalised state.
//!
//! A feature map is `f = M n` for the normalised state `n` and a fixed 8 x 8 matrix `M`.
//! The first layer computes `W f + b = (W M) n + b`, so exporting `W M` gives the same
//! network on the inputs every tool already feeds it (`wdrq eval`, the host, firmware).

use serde::{Deserialize, Serialize};

use crate::nn::mlp::Mlp;
use crate::nn::NnError;
use crate::train::target::STATE;

/// Which linear features of the normalised state the network sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
pub enum FeatureMap {
    /// The normalised state as is: `(x, goal, obstacle 1, obstacle 2)`.
    Absolute,
    /// Offsets from the robot: `(goal - x, obstacle 1 - x, obstacle 2 - x, x)`. The value
    /// mostly depends on these; `x` stays for the borders.
    #[default]
    Relative,
}

impl FeatureMap {
    /// CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Absolute => "absolute",
            Self::Relative => "relative",
        }
    }

    /// The matrix `M` (row `k` gives feature `k` as a combination of the inputs).
    pub fn matrix(self) -> [[f32; STATE]; STATE] {
        let mut m = [[0.0f32; STATE]; STATE];
        match self {
            Self::Absolute => {
                for (k, row) in m.iter_mut().enumerate() {
                    row[k] = 1.0;
                }
            }
            Self::Relative => {
                for (pair, row) in m.chunks_exact_mut(2).take(3).enumerate() {
                    // Features 2p, 2p+1 = entity p+1 (goal, obstacle 1, obstacle 2) minus x.
                    for axis in 0..2 {
                        row[axis][2 * (pair + 1) + axis] = 1.0;
                        row[axis][axis] = -1.0;
                    }
                }
                m[6][0] = 1.0;
                m[7][1] = 1.0;
            }
        }
        m
    }

    /// Appends the features of normalised state `n` to `out`.
    pub fn extend(self, n: &[f32; STATE], out: &mut Vec<f32>) {
        match self {
            Self::Absolute => out.extend_from_slice(n),
            Self::Relative => out.extend_from_slice(&[
                n[2] - n[0],
                n[3] - n[1],
                n[4] - n[0],
                n[5] - n[1],
                n[6] - n[0],
                n[7] - n[1],
                n[0],
                n[1],
            ]),
        }
    }

    /// The network on normalised states: the first layer's weights become `W M`.
    ///
    /// Computed in f64 and rounded once per weight; the entries of `M` are 0 and +-1, so
    /// each folded weight is a sum of at most four weights.
    pub fn fold(self, net: &Mlp) -> Result<Mlp, NnError> {
        let mut out = net.clone();
        let Some(first) = out.layers.first_mut() else {
            return Err(NnError::Architecture("a network without layers".into()));
        };
        if first.inputs != STATE {
            return Err(NnError::Architecture(format!(
                "feature fold needs {STATE} inputs, the network has {}",
                first.inputs
            )));
        }
        let m = self.matrix();
        let src = &net.layers[0].w;
        for (o, row) in first.w.chunks_exact_mut(STATE).enumerate() {
            let w = &src[o * STATE..(o + 1) * STATE];
            for (j, slot) in row.iter_mut().enumerate() {
                let v: f64 = (0..STATE).map(|k| w[k] as f64 * m[k][j] as f64).sum();
                *slot = v as f32;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::mlp::{Head, Workspace};

    #[test]
    fn extend_agrees_with_the_matrix_and_the_fold_with_the_features() {
        let net = Mlp::new(&[8, 12, 9], Head::Plain, 3).unwrap();
        let n = [0.3, -0.2, 0.5, 0.1, -0.7, 0.4, 0.0, 0.4];
        for map in [FeatureMap::Absolute, FeatureMap::Relative] {
            let mut f = Vec::new();
            map.extend(&n, &mut f);
            let m = map.matrix();
            for (k, row) in m.iter().enumerate() {
                let want: f32 = row.iter().zip(&n).map(|(a, b)| a * b).sum();
                assert!((f[k] - want).abs() < 1e-6, "{map:?} feature {k}");
            }
            let folded = map.fold(&net).unwrap();
            let (mut wa, mut wb) = (Workspace::new(), Workspace::new());
            let qa = net.forward(&f, 1, &mut wa).unwrap().to_vec();
            let qb = folded.forward(&n, 1, &mut wb).unwrap();
            for (a, b) in qa.iter().zip(qb) {
                assert!((a - b).abs() < 1e-5, "{map:?}: {a} vs {b}");
            }
        }
    }
}
