//! The Wasserstein dual of the robust expectation, solved exactly over a finite candidate set.
//!
//! For a nominal law `P_hat = sum_i p_i delta(s_i)` and radius `eps`, strong duality for the
//! type-1 Wasserstein ball (Esfahani & Kuhn 2018; Gao & Kleywegt 2016) gives
//!
//! ```text
//! inf_{W1(P, P_hat) <= eps} E_P[h] = sup_{lambda >= 0} -lambda eps + sum_i p_i inf_z [h(z) + lambda ||z - s_i||]
//! ```
//!
//! Here the inner infimum runs over a finite set of candidate points `z` per atom (its own
//! point at cost 0, the other atoms, collision witnesses). A finite set can only make each
//! inner minimum larger than the true infimum, so the value computed here is an upper bound
//! on the true robust value: never more pessimistic than the exact dual, and at least the
//! value of the worst law supported on the candidates.
//!
//! Over a finite set each inner term `g_i(lambda) = min_z (h(z) + lambda c_i(z))` is the lower
//! envelope of lines, concave and piecewise linear, with its breakpoints on the lower convex
//! hull of the points `(c_i(z), h(z))`. So the outer function is concave piecewise linear, its
//! slope is `-eps + sum_i p_i c_i(z_i*(lambda))`, and the maximiser is the first breakpoint
//! where that slope turns non-positive: found exactly by sorting breakpoints, with no
//! bracket guess and no line-search tolerance. The usual upper bracket (a multiplier large
//! enough that every inner minimum is the atom itself, often guessed from `L_h` and widened)
//! is simply the largest breakpoint here.

/// A point the adversary may move an atom's mass to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Transport cost `||z - s_i||` from the atom.
    pub cost: f64,
    /// `h(z)`.
    pub value: f64,
}

/// The optimum of one dual problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DualSolution {
    /// The robust value `sup_lambda ...` (over the finite candidate set).
    pub value: f64,
    /// The maximising multiplier `lambda*`.
    pub lambda: f64,
    /// The nominal expectation `sum_i p_i h(s_i)`.
    pub nominal: f64,
}

/// One atom's lower hull: a range of `vertices`, cost ascending and value descending.
#[derive(Debug, Clone, Copy)]
struct AtomHull {
    weight: f64,
    start: usize,
    end: usize,
}

/// Reusable scratch for solving many dual problems without allocating.
#[derive(Debug, Default, Clone)]
pub struct DualSolver {
    vertices: Vec<Candidate>,
    atoms: Vec<AtomHull>,
    /// `(lambda, slope change when lambda passes it)`.
    breaks: Vec<(f64, f64)>,
    /// Slope of the outer function just above `lambda = 0`, before `-eps`.
    slope_at_zero: f64,
    nominal: f64,
}

impl DualSolver {
    /// An empty solver.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts a new problem.
    pub fn clear(&mut self) {
        self.vertices.clear();
        self.atoms.clear();
        self.breaks.clear();
        self.slope_at_zero = 0.0;
        self.nominal = 0.0;
    }

    /// Adds an atom of probability `weight` whose own value is `own` (`h(s_i)`, cost 0).
    ///
    /// `candidates` must be sorted by ascending cost (costs >= 0); candidates worth no less
    /// than the best already seen are dominated and dropped on the fly, so callers may pass
    /// every point they have.
    pub fn add_atom(
        &mut self,
        weight: f64,
        own: f64,
        candidates: impl IntoIterator<Item = Candidate>,
    ) {
        let start = self.vertices.len();
        self.vertices.push(Candidate {
            cost: 0.0,
            value: own,
        });
        for c in candidates {
            let last = self.vertices[self.vertices.len() - 1];
            // NaN values or costs fail these comparisons and are dropped with the dominated.
            let improves = c.value < last.value && c.cost >= 0.0;
            if !improves {
                continue;
            }
            // Costs arrive in ascending order, so only an equal-cost vertex can be dominated.
            while self.vertices.len() > start
                && self.vertices[self.vertices.len() - 1].cost >= c.cost
            {
                self.vertices.pop();
            }
            self.vertices.push(c);
            while self.vertices.len() - start >= 3 && !self.keeps_middle() {
                let len = self.vertices.len();
                self.vertices.remove(len - 2);
            }
        }
        let end = self.vertices.len();
        let hull = &self.vertices[start..end];
        for pair in hull.windows(2) {
            let (a, b) = (pair[0], pair[1]);
            let lambda = (a.value - b.value) / (b.cost - a.cost);
            self.breaks.push((lambda, -weight * (b.cost - a.cost)));
        }
        self.slope_at_zero += weight * hull[hull.len() - 1].cost;
        self.nominal += weight * own;
        self.atoms.push(AtomHull { weight, start, end });
    }

    /// Whether the second-to-last vertex stays on the lower convex hull.
    fn keeps_middle(&self) -> bool {
        let n = self.vertices.len();
        let (a, b, c) = (
            self.vertices[n - 3],
            self.vertices[n - 2],
            self.vertices[n - 1],
        );
        // Counter-clockwise turn a -> b -> c keeps b on the lower hull.
        (b.cost - a.cost) * (c.value - a.value) - (b.value - a.value) * (c.cost - a.cost) > 0.0
    }

    /// `sum_i p_i min_z (h(z) + lambda c_i(z))`, the inner part at `lambda`.
    fn inner(&self, lambda: f64) -> f64 {
        self.atoms
            .iter()
            .map(|a| {
                let best = self.vertices[a.start..a.end]
                    .iter()
                    .map(|v| v.value + lambda * v.cost)
                    .fold(f64::INFINITY, f64::min);
                a.weight * best
            })
            .sum()
    }

    /// The outer objective `-lambda eps + sum_i p_i min_z (...)` at a given `lambda`.
    pub fn objective(&self, lambda: f64, eps: f64) -> f64 {
        -lambda * eps + self.inner(lambda)
    }

    /// Solves the problem built so far for radius `eps` (negative counts as 0, `+inf` moves
    /// all mass to the worst candidates, NaN gives a NaN value).
    pub fn solve(&mut self, eps: f64) -> DualSolution {
        if eps.is_nan() {
            return DualSolution {
                value: f64::NAN,
                lambda: f64::NAN,
                nominal: self.nominal,
            };
        }
        let eps = eps.max(0.0);
        if self.atoms.is_empty() {
            return DualSolution {
                value: 0.0,
                lambda: 0.0,
                nominal: 0.0,
            };
        }
        if eps == f64::INFINITY {
            // An unbounded budget moves every atom's mass to its worst candidate.
            return DualSolution {
                value: self.inner(0.0),
                lambda: 0.0,
                nominal: self.nominal,
            };
        }
        self.breaks.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        let mut slope = self.slope_at_zero - eps;
        let mut lambda = 0.0;
        if slope > 0.0 {
            // Past the largest breakpoint every atom keeps its own point and the slope is -eps,
            // so with eps > 0 the loop always stops; with eps = 0 the value is the nominal mean.
            lambda = self.breaks.last().map_or(0.0, |b| b.0);
            for &(at, change) in &self.breaks {
                slope += change;
                if slope <= 0.0 {
                    lambda = at;
                    break;
                }
            }
        }
        let value = if eps == 0.0 && slope > 0.0 {
            self.nominal
        } else {
            self.objective(lambda, eps).min(self.nominal)
        };
        DualSolution {
            value,
            lambda,
            nominal: self.nominal,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The 1-D ramp `h(z) = -k clamp(z - t, 0, 1)`: its inner minimum over the line is attained
    /// at a kink (`t`, `t + 1`) or at the atom, so those candidates make the dual exact.
    fn ramp_problem(k: f64, t: f64, atoms: &[f64], eps: f64) -> DualSolution {
        let h = |z: f64| -k * (z - t).clamp(0.0, 1.0);
        let mut solver = DualSolver::new();
        for &s in atoms {
            let mut cands: Vec<Candidate> = [t, t + 1.0]
                .iter()
                .chain(atoms)
                .map(|&z| Candidate {
                    cost: (z - s).abs(),
                    value: h(z),
                })
                .collect();
            cands.sort_by(|a, b| a.cost.total_cmp(&b.cost));
            solver.add_atom(1.0 / atoms.len() as f64, h(s), cands);
        }
        solver.solve(eps)
    }

    /// Two atoms at `t - 0.2` and `t - 1`, slope 3: the adversary moves the nearer atom's mass
    /// to `t + 1` first (rate k / 1.2 per unit transported) until it is used up at
    /// `eps = 0.6`, then the farther one's (rate k / 2), until everything sits at `-k`.
    #[test]
    fn one_dimensional_ramp_matches_the_analytic_worst_case() {
        let (k, t) = (3.0, 1.0);
        let atoms = [t - 0.2, t - 1.0];
        let analytic = |eps: f64| {
            if eps <= 0.6 {
                -eps * k / 1.2
            } else {
                (-k / 2.0 - (eps - 0.6) * k / 2.0).max(-k)
            }
        };
        for eps in [0.0, 0.05, 0.3, 0.6, 0.9, 1.6, 3.0] {
            let sol = ramp_problem(k, t, &atoms, eps);
            assert!(
                (sol.value - analytic(eps)).abs() < 1e-5,
                "eps {eps}: dual {} vs analytic {}",
                sol.value,
                analytic(eps)
            );
        }
        // the multiplier is the adversary's marginal rate
        assert!((ramp_problem(k, t, &atoms, 0.3).lambda - k / 1.2).abs() < 1e-9);
        assert!((ramp_problem(k, t, &atoms, 1.0).lambda - k / 2.0).abs() < 1e-9);
    }

    /// A random instance: `n` atoms in the plane, `m` extra points, `h` = `lip * dist to a
    /// point` minus a drop inside a disk (so it is not Lipschitz there, like the terminal jump).
    #[derive(Debug, Clone)]
    struct Instance {
        atoms: Vec<(f64, f64, f64)>,
        extras: Vec<(f64, f64)>,
        lip: f64,
        drop: f64,
    }

    fn instance() -> impl Strategy<Value = Instance> {
        (
            prop::collection::vec((-2.0..2.0f64, -2.0..2.0f64, 0.1..1.0f64), 1..12),
            prop::collection::vec((-3.0..3.0f64, -3.0..3.0f64), 0..12),
            0.0..3.0f64,
            0.0..2.0f64,
        )
            .prop_map(|(atoms, extras, lip, drop)| Instance {
                atoms,
                extras,
                lip,
                drop,
            })
    }

    impl Instance {
        fn h(&self, x: f64, y: f64) -> f64 {
            let smooth = -self.lip * ((x - 1.0).powi(2) + (y - 0.5).powi(2)).sqrt();
            let jump = if x * x + y * y < 0.25 { self.drop } else { 0.0 };
            smooth - jump
        }

        fn solver(&self) -> DualSolver {
            let total: f64 = self.atoms.iter().map(|a| a.2).sum();
            let points: Vec<(f64, f64)> = self
                .atoms
                .iter()
                .map(|a| (a.0, a.1))
                .chain(self.extras.iter().copied())
                .collect();
            let mut solver = DualSolver::new();
            for &(x, y, w) in &self.atoms {
                let mut cands: Vec<Candidate> = points
                    .iter()
                    .map(|&(zx, zy)| Candidate {
                        cost: ((zx - x).powi(2) + (zy - y).powi(2)).sqrt(),
                        value: self.h(zx, zy),
                    })
                    .collect();
                cands.sort_by(|a, b| a.cost.total_cmp(&b.cost));
                solver.add_atom(w / total, self.h(x, y), cands);
            }
            solver
        }
    }

    proptest! {
        /// The exact breakpoint search finds the maximum of the concave outer function: no
        /// multiplier on a fine grid does better, and the value is attained at lambda*.
        #[test]
        fn breakpoint_search_finds_the_maximum(inst in instance(), eps in 0.0..1.5f64) {
            let mut solver = inst.solver();
            let sol = solver.solve(eps);
            let at_lambda = solver.objective(sol.lambda, eps).min(sol.nominal);
            prop_assert!((sol.value - at_lambda).abs() < 1e-9);
            for i in 0..=400 {
                let lambda = i as f64 * 0.05;
                prop_assert!(solver.objective(lambda, eps) <= sol.value + 1e-9,
                    "lambda {} beats lambda* {}", lambda, sol.lambda);
            }
        }

        /// Between the Lipschitz bound and the nominal mean, when h is L-Lipschitz.
        #[test]
        fn between_the_lipschitz_bound_and_the_nominal_mean(mut inst in instance(), eps in 0.0..1.5f64) {
            inst.drop = 0.0;
            let sol = inst.solver().solve(eps);
            prop_assert!(sol.value <= sol.nominal + 1e-12);
            prop_assert!(sol.value >= sol.nominal - eps * inst.lip - 1e-9,
                "{} below the Lipschitz bound {}", sol.value, sol.nominal - eps * inst.lip);
        }

        /// eps = 0 is the nominal mean, and a larger ball is never worth more.
        #[test]
        fn nominal_at_zero_and_monotone_in_eps(inst in instance(), a in 0.0..1.5f64, b in 0.0..1.5f64) {
            let mut solver = inst.solver();
            let zero = solver.solve(0.0);
            prop_assert!((zero.value - zero.nominal).abs() < 1e-12);
            let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
            let v_lo = solver.solve(lo).value;
            let v_hi = solver.solve(hi).value;
            prop_assert!(v_hi <= v_lo + 1e-12, "eps {} -> {}, eps {} -> {}", lo, v_lo, hi, v_hi);
        }
    }

    #[test]
    fn an_unbounded_radius_moves_all_mass_to_the_worst_candidate_and_nan_is_nan() {
        let mut solver = DualSolver::new();
        let cands = [
            Candidate {
                cost: 0.5,
                value: -1.0,
            },
            Candidate {
                cost: 3.0,
                value: -4.0,
            },
        ];
        solver.add_atom(0.5, 1.0, cands);
        solver.add_atom(0.5, 0.0, cands);
        assert_eq!(solver.solve(f64::INFINITY).value, -4.0);
        assert!(solver.solve(f64::NAN).value.is_nan());
        assert_eq!(solver.solve(-1.0).value, solver.solve(0.0).value);
    }

    #[test]
    fn an_atom_with_nothing_worse_nearby_keeps_its_value() {
        let mut solver = DualSolver::new();
        solver.add_atom(
            1.0,
            -1.0,
            [Candidate {
                cost: 0.5,
                value: 0.0,
            }],
        );
        let sol = solver.solve(0.3);
        assert_eq!(sol.value, -1.0);
        assert_eq!(sol.lambda, 0.0);
    }
}
