//! Designs of sensitivity studies on the unit cube: Morris trajectories and Saltelli's
//! A/B/AB matrices from a Sobol sequence. Each is a pure function of its sizes and a
//! `design_seed`, so the service can rebuild a stored sweep's design to read its cases.

use mudcrack_engine::rng::Rng;

/// Largest number of factors of a Sobol design: Saltelli's scheme draws 2D dimensions, and
/// [`JOE_KUO`] with van der Corput's make 24.
pub const SOBOL_MAX_FACTORS: usize = JOE_KUO.len().div_ceil(2);

/// Morris's one-at-a-time trajectories (Morris 1991; Campolongo et al. 2007, without
/// their selection of spread-out trajectories): each starts at a random point of a
/// `levels`-grid and moves every factor once, in a random order, by +-delta with
/// delta = levels / (2 (levels - 1)). It has `trajectories * (factors + 1)` points.
#[derive(Debug, Clone, PartialEq)]
pub struct MorrisDesign {
    pub factors: usize,
    pub delta: f64,
    pub trajectories: Vec<Trajectory>,
}

/// One trajectory: `factors + 1` points; step `j` goes from point `j` to `j + 1` by moving
/// factor `steps[j].0` by `steps[j].1` (+delta or -delta).
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    pub points: Vec<Vec<f64>>,
    pub steps: Vec<(usize, f64)>,
}

impl MorrisDesign {
    /// `levels` must be even and at least 2 (the sweep spec checks it): then every level
    /// below 1 - delta is a start and the moves stay on the grid.
    pub fn new(factors: usize, trajectories: usize, levels: u32, seed: u64) -> MorrisDesign {
        assert!(
            levels >= 2 && levels.is_multiple_of(2),
            "Morris levels must be even"
        );
        let p = levels as f64;
        let delta = p / (2.0 * (p - 1.0));
        // A move is p/2 levels; the levels are kept as integers, so that a grid point is
        // the same value (and scene) however a trajectory reached it.
        let jump = (levels / 2) as u64;
        let at = |level: u64| level as f64 / (p - 1.0);
        let mut rng = Rng::new(seed);
        let trajectories = (0..trajectories)
            .map(|_| {
                // Per factor: its low level (below 1 - delta) and whether the trajectory
                // starts a jump above it and moves down.
                let mut level: Vec<u64> = Vec::with_capacity(factors);
                let mut down = Vec::with_capacity(factors);
                for _ in 0..factors {
                    let low = rng.next_u64() % jump;
                    let d = rng.next_u64() % 2 == 1;
                    level.push(if d { low + jump } else { low });
                    down.push(d);
                }
                let order = shuffled(factors, &mut rng);
                let mut points = vec![level.iter().map(|&l| at(l)).collect::<Vec<f64>>()];
                let mut steps = Vec::with_capacity(factors);
                for i in order {
                    let step = if down[i] {
                        level[i] -= jump;
                        -delta
                    } else {
                        level[i] += jump;
                        delta
                    };
                    steps.push((i, step));
                    points.push(level.iter().map(|&l| at(l)).collect());
                }
                Trajectory { points, steps }
            })
            .collect();
        MorrisDesign {
            factors,
            delta,
            trajectories,
        }
    }

    /// Every point, trajectory by trajectory.
    pub fn points(&self) -> Vec<Vec<f64>> {
        self.trajectories
            .iter()
            .flat_map(|t| t.points.iter().cloned())
            .collect()
    }
}

/// The points 0..n of a Fisher-Yates shuffle.
fn shuffled(n: usize, rng: &mut Rng) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
    v
}

/// Saltelli's scheme (Saltelli 2002; Saltelli et al. 2010): two independent samples A and B
/// of `n` points, and for every factor i the matrix AB_i (A with column i from B) and, for
/// second-order indices, BA_i (B with column i from A). The rows of A and B are the first
/// and last `factors` dimensions of a Sobol sequence, digitally shifted by `design_seed`.
#[derive(Debug, Clone, PartialEq)]
pub struct SaltelliDesign {
    pub factors: usize,
    pub n: usize,
    pub second_order: bool,
    pub a: Vec<Vec<f64>>,
    pub b: Vec<Vec<f64>>,
}

/// Which matrix a point of a Saltelli design belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    A,
    B,
    /// A with factor i from B.
    AB(usize),
    /// B with factor i from A.
    BA(usize),
}

impl SaltelliDesign {
    /// `n` should be a power of two, where a Sobol sequence is balanced (the sweep spec
    /// insists); `factors` at most [`SOBOL_MAX_FACTORS`].
    pub fn new(factors: usize, n: usize, second_order: bool, seed: u64) -> SaltelliDesign {
        let rows = sobol_points(n, 2 * factors, seed);
        let a = rows.iter().map(|r| r[..factors].to_vec()).collect();
        let b = rows.iter().map(|r| r[factors..].to_vec()).collect();
        SaltelliDesign {
            factors,
            n,
            second_order,
            a,
            b,
        }
    }

    /// Points per sample row: A, AB_1..AB_D, [BA_1..BA_D,] B.
    pub fn stride(&self) -> usize {
        if self.second_order {
            2 * self.factors + 2
        } else {
            self.factors + 2
        }
    }

    /// The role of point `k` of the sample row `k / stride`.
    pub fn role(&self, k: usize) -> Role {
        let d = self.factors;
        match k % self.stride() {
            0 => Role::A,
            m if m <= d => Role::AB(m - 1),
            m if self.second_order && m <= 2 * d => Role::BA(m - d - 1),
            _ => Role::B,
        }
    }

    /// Every point: row by row, in the order of [`SaltelliDesign::role`].
    pub fn points(&self) -> Vec<Vec<f64>> {
        let mut out = Vec::with_capacity(self.n * self.stride());
        for (a, b) in self.a.iter().zip(&self.b) {
            for k in 0..self.stride() {
                out.push(match self.role(k) {
                    Role::A => a.clone(),
                    Role::B => b.clone(),
                    Role::AB(i) => {
                        let mut x = a.clone();
                        x[i] = b[i];
                        x
                    }
                    Role::BA(i) => {
                        let mut x = b.clone();
                        x[i] = a[i];
                        x
                    }
                });
            }
        }
        out
    }
}

/// Joe and Kuo's direction numbers (new-joe-kuo-6.21201) for dimensions 2..=24, each as
/// (s, a, m_1..m_s): the degree of the primitive polynomial, its inner coefficients, and
/// the initial direction numbers. Dimension 1 is van der Corput's and needs none.
const JOE_KUO: [(u32, u32, &[u32]); 23] = [
    (1, 0, &[1]),
    (2, 1, &[1, 3]),
    (3, 1, &[1, 3, 1]),
    (3, 2, &[1, 1, 1]),
    (4, 1, &[1, 1, 3, 3]),
    (4, 4, &[1, 3, 5, 13]),
    (5, 2, &[1, 1, 5, 5, 17]),
    (5, 4, &[1, 1, 5, 5, 5]),
    (5, 7, &[1, 1, 7, 11, 19]),
    (5, 11, &[1, 1, 5, 1, 1]),
    (5, 13, &[1, 1, 1, 3, 11]),
    (5, 14, &[1, 3, 5, 5, 31]),
    (6, 1, &[1, 3, 3, 9, 7, 49]),
    (6, 13, &[1, 1, 1, 15, 21, 21]),
    (6, 16, &[1, 3, 1, 13, 27, 49]),
    (6, 19, &[1, 1, 1, 15, 7, 5]),
    (6, 22, &[1, 3, 1, 15, 13, 25]),
    (6, 25, &[1, 1, 5, 5, 19, 61]),
    (7, 1, &[1, 3, 7, 11, 23, 15, 103]),
    (7, 4, &[1, 3, 7, 13, 13, 15, 69]),
    (7, 7, &[1, 1, 3, 13, 7, 35, 63]),
    (7, 8, &[1, 3, 5, 9, 1, 25, 53]),
    (7, 14, &[1, 3, 1, 13, 9, 35, 107]),
];

/// Direction numbers of one dimension (0-based), as 32-bit fractions (Joe and Kuo 2008).
fn directions(dim: usize) -> [u32; 32] {
    let mut v = [0u32; 32];
    if dim == 0 {
        for (k, x) in v.iter_mut().enumerate() {
            *x = 1 << (31 - k);
        }
        return v;
    }
    let (s, a, m) = JOE_KUO[dim - 1];
    let s = s as usize;
    for k in 0..32 {
        v[k] = if k < s {
            m[k] << (31 - k)
        } else {
            let mut x = v[k - s] ^ (v[k - s] >> s);
            for j in 1..s {
                if (a >> (s - 1 - j)) & 1 == 1 {
                    x ^= v[k - j];
                }
            }
            x
        };
    }
    v
}

/// The first `n` points of a `dims`-dimensional Sobol sequence (Gray-code order, point 0
/// included), each dimension XORed with a random 32-bit shift drawn from `seed`. A digital
/// shift keeps the net's balance (every dyadic box of the first 2^k points holds its share)
/// and makes the design depend on its seed. Points are the centres of their 2^-32 cells,
/// so none is exactly 0 or 1.
fn sobol_points(n: usize, dims: usize, seed: u64) -> Vec<Vec<f64>> {
    assert!(dims <= JOE_KUO.len() + 1, "at most 24 Sobol dimensions");
    let dirs: Vec<[u32; 32]> = (0..dims).map(directions).collect();
    let mut rng = Rng::new(seed);
    let shift: Vec<u32> = (0..dims).map(|_| (rng.next_u64() >> 32) as u32).collect();
    let mut x = vec![0u32; dims];
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        if i > 0 {
            // Gray code: point i differs from point i-1 in the direction of the lowest
            // zero bit of i-1.
            let c = (i - 1).trailing_ones() as usize;
            for (xd, dir) in x.iter_mut().zip(&dirs) {
                *xd ^= dir[c];
            }
        }
        out.push(
            x.iter()
                .zip(&shift)
                .map(|(&xd, &s)| ((xd ^ s) as f64 + 0.5) / 4_294_967_296.0)
                .collect(),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unshifted_sobol_sequence_starts_as_published() {
        // Joe and Kuo's sequence in 3 dimensions begins (0,0,0), (.5,.5,.5),
        // (.75,.25,.25), (.25,.75,.75), (.375,.375,.625), (.875,.875,.125).
        // With seed shifts removed (XOR the first point's shift back), the points match.
        let pts = sobol_points(6, 3, 7);
        let first = &pts[0];
        let expect = [
            [0.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.75, 0.25, 0.25],
            [0.25, 0.75, 0.75],
            [0.375, 0.375, 0.625],
            [0.875, 0.875, 0.125],
        ];
        for (p, e) in pts.iter().zip(expect) {
            for d in 0..3 {
                let bits = |u: f64| (u * 4_294_967_296.0 - 0.5) as u32;
                let unshifted = (bits(p[d]) ^ bits(first[d])) as f64 / 4_294_967_296.0;
                assert_eq!(unshifted, e[d], "dimension {d}");
            }
        }
    }

    #[test]
    fn sixteen_sobol_points_fill_every_sixteenth_of_each_axis_once() {
        // The balance a power of two buys: the first 2^k points put one point in each
        // 1/2^k interval of every dimension, whatever the digital shift.
        for dims in [1, 10, 24] {
            let pts = sobol_points(16, dims, 3);
            for d in 0..dims {
                let mut cells: Vec<usize> = pts.iter().map(|p| (p[d] * 16.0) as usize).collect();
                cells.sort_unstable();
                assert_eq!(
                    cells,
                    (0..16).collect::<Vec<_>>(),
                    "dimension {d} of {dims}"
                );
            }
        }
    }

    #[test]
    fn morris_trajectories_move_each_factor_once_by_delta_on_the_grid() {
        let m = MorrisDesign::new(5, 20, 4, 11);
        assert_eq!(m.delta, 2.0 / 3.0);
        assert_eq!(m.points().len(), 20 * 6);
        for t in &m.trajectories {
            let mut moved: Vec<usize> = t.steps.iter().map(|s| s.0).collect();
            moved.sort_unstable();
            assert_eq!(moved, vec![0, 1, 2, 3, 4]);
            for (j, &(i, step)) in t.steps.iter().enumerate() {
                for k in 0..5 {
                    let change = t.points[j + 1][k] - t.points[j][k];
                    let expect = if k == i { step } else { 0.0 };
                    assert!((change - expect).abs() < 1e-12);
                }
            }
            for x in t.points.iter().flatten() {
                // Exactly a grid value, however the trajectory got there.
                assert!([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0].contains(x), "{x}");
            }
        }
        assert_eq!(
            m,
            MorrisDesign::new(5, 20, 4, 11),
            "the same seed, the same design"
        );
        assert_ne!(m, MorrisDesign::new(5, 20, 4, 12));
    }

    #[test]
    fn saltelli_points_take_one_column_from_the_other_matrix() {
        let s = SaltelliDesign::new(3, 8, true, 5);
        let pts = s.points();
        assert_eq!(pts.len(), 8 * 8);
        for j in 0..8 {
            let row = &pts[j * 8..(j + 1) * 8];
            assert_eq!(row[0], s.a[j]);
            assert_eq!(row[7], s.b[j]);
            for i in 0..3 {
                let (ab, ba) = (&row[1 + i], &row[4 + i]);
                for (k, (&a, &b)) in s.a[j].iter().zip(&s.b[j]).enumerate() {
                    assert_eq!(ab[k], if k == i { b } else { a });
                    assert_eq!(ba[k], if k == i { a } else { b });
                }
            }
        }
        assert_eq!(s.role(9), Role::AB(0));
        assert_eq!(s.role(12), Role::BA(0));
        assert_eq!(s.role(15), Role::B);
    }
}
