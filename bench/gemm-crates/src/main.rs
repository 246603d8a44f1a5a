//! Single-thread GFLOP/s of `matrixmultiply`, `gemm` and `faer` on the trainer's layer
//! products (forward `X W^T`, weight gradient `D^T X`, input gradient `D W`, with the trainer's
//! row-major layouts and strides) for the paper network 8-150-150-9 at batch sizes 32, 256 and
//! 2048, and the DR target's 1e4-row forward products. Best of five timed runs each.

use std::time::Instant;
/// Deterministic values in [-0.5, 0.5).
fn fill(n: usize, s: u32) -> Vec<f32> {
    let mut x = s;
    (0..n)
        .map(|_| {
            x = x.wrapping_mul(1664525).wrapping_add(1013904223);
            (x >> 8) as f32 / 16777216.0 - 0.5
        })
        .collect()
}
/// Best rate (GFLOP/s) of five runs of at least 50 ms.
fn time<F: FnMut()>(flops: f64, mut f: F) -> f64 {
    f();
    let mut best = 0.0f64;
    for _ in 0..5 {
        let mut reps = 1usize;
        loop {
            let t = Instant::now();
            for _ in 0..reps {
                f();
            }
            let s = t.elapsed().as_secs_f64();
            if s > 0.05 {
                best = best.max(flops * reps as f64 / s / 1e9);
                break;
            }
            reps *= 2;
        }
    }
    best
}
/// `C (m x n) = A B + beta C`: dimensions and (row, column) strides of A and B; C row-major.
#[derive(Clone, Copy)]
struct Call {
    m: usize,
    k: usize,
    n: usize,
    rsa: usize,
    csa: usize,
    rsb: usize,
    csb: usize,
    beta: f32,
}
/// One product through crate `which` (0 matrixmultiply, 1 gemm, 2 faer).
fn run(which: u8, c: Call, a: &[f32], b: &[f32], out: &mut [f32]) {
    let Call {
        m,
        k,
        n,
        rsa,
        csa,
        rsb,
        csb,
        beta,
    } = c;
    // SAFETY: the callers size a, b and out for exactly these dimensions and strides.
    unsafe {
        match which {
            0 => matrixmultiply::sgemm(
                m,
                k,
                n,
                1.0,
                a.as_ptr(),
                rsa as isize,
                csa as isize,
                b.as_ptr(),
                rsb as isize,
                csb as isize,
                beta,
                out.as_mut_ptr(),
                n as isize,
                1,
            ),
            1 => gemm::gemm(
                m,
                n,
                k,
                out.as_mut_ptr(),
                1,
                n as isize,
                beta != 0.0,
                a.as_ptr(),
                csa as isize,
                rsa as isize,
                b.as_ptr(),
                csb as isize,
                rsb as isize,
                beta,
                1.0f32,
                false,
                false,
                false,
                gemm::Parallelism::None,
            ),
            _ => {
                use faer::{MatMut, MatRef};
                let am =
                    MatRef::<f32>::from_raw_parts(a.as_ptr(), m, k, rsa as isize, csa as isize);
                let bm =
                    MatRef::<f32>::from_raw_parts(b.as_ptr(), k, n, rsb as isize, csb as isize);
                let cm = MatMut::<f32>::from_raw_parts_mut(out.as_mut_ptr(), m, n, n as isize, 1);
                let acc = if beta == 0.0 {
                    faer::Accum::Replace
                } else {
                    faer::Accum::Add
                };
                faer::linalg::matmul::matmul(cm, acc, am, bm, 1.0f32, faer::Par::Seq);
            }
        }
    }
}
fn main() {
    println!(
        "{:<34} {:>7} {:>7} {:>7}",
        "call (rows, in, out)", "mm", "gemm", "faer"
    );
    let mut tot = [0.0f64; 3];
    for rows in [32usize, 256, 2048, 10000] {
        for (ni, no) in [(8usize, 150usize), (150, 150), (150, 9)] {
            let x = fill(rows * ni, 1);
            let w = fill(no * ni, 2);
            let d = fill(rows * no, 3);
            let calls = [
                (
                    "fwd  X W^T",
                    Call {
                        m: rows,
                        k: ni,
                        n: no,
                        rsa: ni,
                        csa: 1,
                        rsb: 1,
                        csb: ni,
                        beta: 0.0,
                    },
                    &x,
                    &w,
                    rows * no,
                ),
                (
                    "dW += D^T X",
                    Call {
                        m: no,
                        k: rows,
                        n: ni,
                        rsa: 1,
                        csa: no,
                        rsb: ni,
                        csb: 1,
                        beta: 1.0,
                    },
                    &d,
                    &x,
                    no * ni,
                ),
                (
                    "dX = D W",
                    Call {
                        m: rows,
                        k: no,
                        n: ni,
                        rsa: no,
                        csa: 1,
                        rsb: ni,
                        csb: 1,
                        beta: 0.0,
                    },
                    &d,
                    &w,
                    rows * ni,
                ),
            ];
            for (name, c, a, b, len) in calls {
                if rows == 10000 && name != "fwd  X W^T" {
                    continue;
                }
                let mut out = vec![0f32; len];
                let flops = 2.0 * (c.m * c.k * c.n) as f64;
                let g: Vec<f64> = (0..3)
                    .map(|wh| time(flops, || run(wh, c, a, b, &mut out)))
                    .collect();
                // weight: seconds for one call at each rate, summed
                for i in 0..3 {
                    tot[i] += flops / (g[i] * 1e9);
                }
                println!(
                    "{:<34} {:>7.1} {:>7.1} {:>7.1}",
                    format!("{name} ({rows}, {ni}, {no})"),
                    g[0],
                    g[1],
                    g[2]
                );
            }
        }
    }
    println!(
        "sum of per-call times (us): mm {:.0} gemm {:.0} faer {:.0}",
        tot[0] * 1e6,
        tot[1] * 1e6,
        tot[2] * 1e6
    );
}
