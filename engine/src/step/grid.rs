//! The neighbour grid of a rebuild: particles sorted into square cells one largest diameter
//! plus the Verlet skin wide, so that every pair within reach (R_i + R_j + skin) lies in
//! the same or an adjacent cell. The stepper merges the candidates it finds with the old
//! contact list (`Stepper::rebuild`).

use glam::DVec2;
use rayon::prelude::*;

/// Particles per parallel task of the candidate search (the baseline's 8,034 particles make
/// 16 tasks, enough for two cores to share; the size does not change the results).
const BLOCK: usize = 512;

/// A cell grid over the particles' bounding box, kept between rebuilds for its buffers.
#[derive(Debug, Clone, Default)]
pub(super) struct Grid {
    lo: DVec2,
    cell: f64,
    nx: usize,
    ny: usize,
    /// The particles of cell c are `items[start[c]..start[c + 1]]`, in id order.
    start: Vec<u32>,
    items: Vec<u32>,
}

/// The candidates j > i of every free particle i, sorted, as the parallel search found them:
/// one list per block of particles, and where each particle's part of it ends.
pub(super) struct Candidates(Vec<(Vec<u32>, Vec<u32>)>);

impl Candidates {
    /// The candidates of free particle `i`.
    pub fn of(&self, i: usize) -> &[u32] {
        let (found, ends) = &self.0[i / BLOCK];
        let k = i % BLOCK;
        let start = if k == 0 { 0 } else { ends[k - 1] as usize };
        &found[start..ends[k] as usize]
    }
}

impl Grid {
    /// Sorts the particles at `pos` (radii `radius`) into cells of 2 R_max + `skin`, all but
    /// those marked in `left` (particles that have left the sample: in no cell, and not in
    /// the grid's extent).
    pub fn build(&mut self, pos: &[DVec2], radius: &[f64], skin: f64, left: &[bool]) {
        let rmax = radius.iter().copied().fold(0.0, f64::max);
        self.cell = 2.0 * rmax + skin;
        // The particles that go into the grid, with their ids.
        let in_grid = || pos.iter().enumerate().filter(|(k, _)| !left[*k]);
        let (mut lo, mut hi) = (DVec2::splat(f64::INFINITY), DVec2::splat(f64::NEG_INFINITY));
        for (_, &x) in in_grid() {
            lo = lo.min(x);
            hi = hi.max(x);
        }
        self.lo = lo;
        self.nx = (((hi.x - lo.x) / self.cell) as usize + 1).max(1);
        self.ny = (((hi.y - lo.y) / self.cell) as usize + 1).max(1);
        // Counting sort of the particles by cell.
        let cells = self.nx * self.ny;
        self.start.clear();
        self.start.resize(cells + 1, 0);
        for (_, &x) in in_grid() {
            let (cx, cy) = self.cell_of(x);
            self.start[cy * self.nx + cx + 1] += 1;
        }
        for k in 0..cells {
            self.start[k + 1] += self.start[k];
        }
        self.items.clear();
        self.items.resize(self.start[cells] as usize, 0);
        let mut fill = self.start.clone();
        for (k, &x) in in_grid() {
            let (cx, cy) = self.cell_of(x);
            let slot = &mut fill[cy * self.nx + cx];
            self.items[*slot as usize] = k as u32;
            *slot += 1;
        }
    }

    fn cell_of(&self, x: DVec2) -> (usize, usize) {
        (
            (((x.x - self.lo.x) / self.cell) as usize).min(self.nx - 1),
            (((x.y - self.lo.y) / self.cell) as usize).min(self.ny - 1),
        )
    }

    /// The candidates j > i within R_i + R_j + `skin` of each of the first `n_free`
    /// particles (none for a particle marked in `left`), in parallel by blocks of particles:
    /// each list depends only on the grid, so the split changes nothing.
    pub fn candidates_of_free(
        &self,
        pos: &[DVec2],
        radius: &[f64],
        n_free: usize,
        skin: f64,
        left: &[bool],
    ) -> Candidates {
        let candidates_of = |i: usize, out: &mut Vec<u32>| {
            if left[i] {
                return;
            }
            let start = out.len();
            let xi = pos[i];
            let ri = radius[i];
            let (cx, cy) = self.cell_of(xi);
            for yy in cy.saturating_sub(1)..=(cy + 1).min(self.ny - 1) {
                for xx in cx.saturating_sub(1)..=(cx + 1).min(self.nx - 1) {
                    let c = yy * self.nx + xx;
                    let (a, b) = (self.start[c] as usize, self.start[c + 1] as usize);
                    for &j in &self.items[a..b] {
                        let j = j as usize;
                        if j <= i {
                            continue;
                        }
                        let reach = ri + radius[j] + skin;
                        if (pos[j] - xi).length_squared() < reach * reach {
                            out.push(j as u32);
                        }
                    }
                }
            }
            out[start..].sort_unstable();
        };
        Candidates(
            (0..n_free.div_ceil(BLOCK))
                .into_par_iter()
                .map(|b| {
                    let range = b * BLOCK..((b + 1) * BLOCK).min(n_free);
                    let mut found = Vec::with_capacity(8 * range.len());
                    let mut ends = Vec::with_capacity(range.len());
                    for i in range {
                        candidates_of(i, &mut found);
                        ends.push(found.len() as u32);
                    }
                    (found, ends)
                })
                .collect(),
        )
    }
}
