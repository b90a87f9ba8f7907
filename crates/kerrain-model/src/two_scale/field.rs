//! The coarse trend of a whole map ([`CoarseField`]): windows of [`CoarseTrend`]s blended by
//! ramps, evaluated on a lattice and, where a map job asks, tabulated over its nodes
//! ([`super::table`]).

use std::collections::{BTreeMap, HashMap};
use std::sync::Arc;

use faer::Par;
use kerrain_geom::{GridIndex, Xy};
use kerrain_gp::SeHyper;

use super::coarse::CoarseTrend;
use super::knots::{knot_plane, plane_at};
use super::params::*;
use super::table::{DetachedTable, KeepTable, NodeTable, TrendNodes};
use crate::ModelError;

/// A query's lattice cell (its lower-left node) and its position inside it, in `[0, 1)²`.
type LatticeCell = ((i64, i64), (f64, f64));

/// The coarse trend of a whole map: one plane through all knots, and the GP on its
/// residuals conditioned on all knots at once up to [`COARSE_KNOTS`]; beyond that, on a
/// lattice of square windows, each conditioned on the knots within a margin of it and
/// blended with its neighbours by weights that ramp linearly across a band around the
/// window edges (a partition of unity). The lattice follows the knots, never a tiling,
/// so every tile of a run sees the same trend.
#[derive(serde::Serialize, serde::Deserialize)]
pub(super) struct CoarseField {
    /// Absolute position of the knots' frame origin.
    pub(super) origin: Xy,
    /// Lower-left corner of the lattice, window side and ramp half-width (m).
    pub(super) corner: Xy,
    pub(super) size: f64,
    pub(super) ramp: f64,
    pub(super) cols: usize,
    pub(super) rows: usize,
    pub(super) plane: [f64; 3],
    /// Row-major; `None` where no knot is near (the plane alone).
    pub(super) windows: Vec<Option<CoarseTrend>>,
    /// Spacing of the lattice the trend is interpolated from (m), see [`CoarseField::at_all`].
    pub(super) step: f64,
    /// The lattice's nodes over a box, evaluated once ([`CoarseField::tabulate`]): read
    /// instead of evaluated wherever a query's nodes lie inside it.
    pub(super) table: Option<NodeTable>,
}

impl CoarseField {
    pub(super) fn condition(
        origin: Xy,
        knots: Vec<Xy>,
        z: &[f64],
        hyper: SeHyper,
        block: f64,
        par: Par,
    ) -> Result<Self, ModelError> {
        let (mut field, index) = Self::unconditioned(origin, knots, z, hyper, block);
        field.condition_all(&index, z, hyper, block, par)?;
        Ok(field)
    }

    /// Every window conditioned.
    fn condition_all(
        &mut self,
        index: &GridIndex,
        z: &[f64],
        hyper: SeHyper,
        block: f64,
        par: Par,
    ) -> Result<(), ModelError> {
        let all: Vec<usize> = (0..self.windows.len()).collect();
        self.windows = kerrain_gp::par_map(par, &all, |&w| {
            self.condition_window(index, z, hyper, block, w)
        })
        .into_iter()
        .collect::<Result<Vec<_>, _>>()?;
        Ok(())
    }

    /// The field's lattice of windows over `knots`, none conditioned yet, and the knots
    /// indexed by the windows' side, in their order (the index holds them: the map's
    /// knots are not copied).
    fn unconditioned(
        origin: Xy,
        knots: Vec<Xy>,
        z: &[f64],
        hyper: SeHyper,
        block: f64,
    ) -> (Self, GridIndex) {
        let plane = knot_plane(&knots, z);
        let (lo, hi) = kerrain_geom::bounds(&knots);
        let step = hyper.length_scales[0].min(hyper.length_scales[1]) / LATTICE_PER_LENGTH;
        let field = |size: f64, ramp: f64, cols: usize, rows: usize| Self {
            origin,
            corner: lo,
            size,
            ramp,
            cols,
            rows,
            plane,
            windows: (0..cols * rows).map(|_| None).collect(),
            step,
            table: None,
        };
        if knots.len() <= COARSE_KNOTS {
            let side = (hi[0] - lo[0]).max(hi[1] - lo[1]).max(1.0);
            return (
                field(f64::INFINITY, 0.0, 1, 1),
                GridIndex::from_vec(knots, side),
            );
        }
        let size = COARSE_WINDOW_BLOCKS * block;
        let cols = (((hi[0] - lo[0]) / size).ceil() as usize).max(1);
        let rows = (((hi[1] - lo[1]) / size).ceil() as usize).max(1);
        (
            field(size, COARSE_RAMP_BLOCKS * block, cols, rows),
            GridIndex::from_vec(knots, size),
        )
    }

    /// The knots window `w` (row-major) is conditioned on: those within its ramp and
    /// margin, in order.
    fn window_members(&self, index: &GridIndex, w: usize, block: f64) -> Vec<usize> {
        let knots = index.points();
        let (r, c) = (w / self.cols, w % self.cols);
        let size = self.size;
        let (x0, y0) = (
            self.corner[0] + c as f64 * size,
            self.corner[1] + r as f64 * size,
        );
        let reach = self.ramp + COARSE_MARGIN_BLOCKS * block;
        let centre = [x0 + 0.5 * size, y0 + 0.5 * size];
        let mut members = Vec::new();
        index.for_each_within(
            centre,
            (0.5 * size + reach) * std::f64::consts::SQRT_2,
            |j, _| {
                let p = knots[j];
                if p[0] >= x0 - reach
                    && p[0] <= x0 + size + reach
                    && p[1] >= y0 - reach
                    && p[1] <= y0 + size + reach
                {
                    members.push(j);
                }
            },
        );
        members.sort_unstable();
        members
    }

    /// Window `w` conditioned on its knots (`None` where it has none: the plane alone);
    /// `block` is the knots' block side the window's margin is measured in.
    fn condition_window(
        &self,
        index: &GridIndex,
        z: &[f64],
        hyper: SeHyper,
        block: f64,
        w: usize,
    ) -> Result<Option<CoarseTrend>, ModelError> {
        let knots = index.points();
        if self.size.is_infinite() {
            return CoarseTrend::condition_on_plane(knots, z, hyper, self.plane).map(Some);
        }
        let members = self.window_members(index, w, block);
        if members.is_empty() {
            return Ok(None);
        }
        let (wk, wz): (Vec<Xy>, Vec<f64>) = members.iter().map(|&j| (knots[j], z[j])).unzip();
        CoarseTrend::condition_on_plane(&wk, &wz, hyper, self.plane).map(Some)
    }

    /// [`CoarseField::condition`] and then [`CoarseField::tabulate`] over the absolute box
    /// `lo..hi`, the same bits, holding a few rows of windows instead of all: the table is
    /// filled a group of node rows at a time, the window rows those rows weigh conditioned
    /// as they are first needed and dropped once no row left needs them. Where no table
    /// would be made, every window is conditioned and kept. With `keep`, the table's rows
    /// go to it as they are filled and the table is detached (never held whole); it is
    /// then made up to [`DETACHED_NODES_PER_KNOT`] nodes per knot of the windows.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn condition_tabulated(
        origin: Xy,
        knots: Vec<Xy>,
        z: &[f64],
        hyper: SeHyper,
        block: f64,
        lo: Xy,
        hi: Xy,
        par: Par,
        mut keep: Option<&mut dyn KeepTable>,
    ) -> Result<Self, ModelError> {
        let (mut field, index) = Self::unconditioned(origin, knots, z, hyper, block);
        if field.size.is_infinite() {
            field.condition_all(&index, z, hyper, block, par)?;
            field.tabulate(lo, hi, par);
            if let (Some(keep), Some(table)) = (keep, field.table.as_mut()) {
                keep.push(&table.values)?;
                table.detached = Some(keep.finish()?);
                table.values = Vec::new();
            }
            return Ok(field);
        }
        let members: usize = (0..field.windows.len())
            .map(|w| field.window_members(&index, w, block).len())
            .sum();
        let limit = match keep {
            Some(_) => members.saturating_mul(DETACHED_NODES_PER_KNOT),
            None => members,
        };
        let Some([i0, i1, j0, j1]) = field.table_nodes(lo, hi, limit) else {
            field.condition_all(&index, z, hyper, block, par)?;
            return Ok(field);
        };
        let (cols, rows) = ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize);
        // The whole table, or (kept) the rows being filled.
        let mut values = vec![0.0; if keep.is_some() { 0 } else { cols * rows }];
        // The window rows node row `j` weighs.
        let weighed = |j: i64| {
            let w = ramp_weights(j as f64 * field.step, field.rows, field.size, field.ramp);
            let rows = w.iter().filter(|w| w.1 > 0.0).map(|w| w.0);
            (rows.clone().min().unwrap_or(0), rows.max().unwrap_or(0))
        };
        let (mut next_row, mut j) = (0, j0);
        while j <= j1 {
            let (r0, r1) = weighed(j);
            let mut end = j;
            while end < j1 && weighed(end + 1) == (r0, r1) && end - j + 1 < LATTICE_CHUNK as i64 {
                end += 1;
            }
            let width = field.cols;
            field.windows[..r0 * width]
                .iter_mut()
                .for_each(|w| *w = None);
            next_row = next_row.max(r0);
            if next_row <= r1 {
                let fresh: Vec<usize> = (next_row * width..(r1 + 1) * width).collect();
                let conditioned = kerrain_gp::par_map(par, &fresh, |&w| {
                    field.condition_window(&index, z, hyper, block, w)
                });
                for (w, trend) in fresh.into_iter().zip(conditioned) {
                    field.windows[w] = trend?;
                }
                next_row = r1 + 1;
            }
            let chunk = LATTICE_CHUNK as i64;
            let chunks: Vec<[i64; 4]> = (i0..=i1)
                .step_by(LATTICE_CHUNK)
                .map(|i| [i, (i + chunk - 1).min(i1), j, end])
                .collect();
            let filled = kerrain_gp::par_map(par, &chunks, |&bounds| {
                let mut out = Vec::new();
                field.fill_chunk(bounds, &mut |i, j, v| out.push((i, j, v)));
                out
            });
            let first = if keep.is_some() {
                values.clear();
                values.resize((end - j + 1) as usize * cols, 0.0);
                j
            } else {
                j0
            };
            for (i, j, v) in filled.into_iter().flatten() {
                values[(j - first) as usize * cols + (i - i0) as usize] = v;
            }
            if let Some(keep) = keep.as_mut() {
                keep.push(&values)?;
            }
            j = end + 1;
        }
        field.windows.iter_mut().for_each(|w| *w = None);
        let detached = match keep {
            Some(keep) => {
                values = Vec::new();
                Some(keep.finish()?)
            }
            None => None,
        };
        field.table = Some(NodeTable {
            i0,
            j0,
            cols,
            rows,
            values,
            detached,
            attached: None,
        });
        Ok(field)
    }

    /// The lattice nodes `[i0, i1, j0, j1]` a table over the absolute box `lo..hi` holds,
    /// or `None` when none is made: more nodes than `limit`, or beyond the coordinates any
    /// map reaches.
    fn table_nodes(&self, lo: Xy, hi: Xy, limit: usize) -> Option<[i64; 4]> {
        let node = |t: f64, k: usize| (t - self.origin[k] - self.corner[k]) / self.step;
        let (i0, i1) = (node(lo[0], 0).floor() - 1.0, node(hi[0], 0).ceil() + 1.0);
        let (j0, j1) = (node(lo[1], 1).floor() - 1.0, node(hi[1], 1).ceil() + 1.0);
        let nodes = (i1 - i0 + 1.0) * (j1 - j0 + 1.0);
        let bound = LATTICE_MAX_COORDINATE;
        let fits =
            nodes <= limit as f64 && i0 >= -bound && j0 >= -bound && i1 <= bound && j1 <= bound;
        fits.then_some([i0 as i64, i1 as i64, j0 as i64, j1 as i64])
    }

    /// The lattice nodes around the absolute box `lo..hi`, evaluated once (in parallel by
    /// chunk) and kept; the windows are then dropped, and a query beyond the table gets
    /// the plane. A node's value depends on its position alone, so the trend inside the
    /// box is the same bits as before. Nothing is done when the table would hold more
    /// nodes than the windows hold knots (short length-scales over a large map): the
    /// windows are then the smaller.
    pub(super) fn tabulate(&mut self, lo: Xy, hi: Xy, par: Par) {
        let knots: usize = self.windows.iter().flatten().map(|w| w.alpha.len()).sum();
        let Some([i0, i1, j0, j1]) = self.table_nodes(lo, hi, knots) else {
            return;
        };
        let (cols, rows) = ((i1 - i0 + 1) as usize, (j1 - j0 + 1) as usize);
        let chunk = LATTICE_CHUNK as i64;
        let chunks: Vec<[i64; 4]> = (j0..=j1)
            .step_by(LATTICE_CHUNK)
            .flat_map(|j| {
                (i0..=i1)
                    .step_by(LATTICE_CHUNK)
                    .map(move |i| [i, (i + chunk - 1).min(i1), j, (j + chunk - 1).min(j1)])
            })
            .collect();
        let filled = kerrain_gp::par_map(par, &chunks, |&bounds| {
            let mut out = Vec::new();
            self.fill_chunk(bounds, &mut |i, j, v| out.push((i, j, v)));
            out
        });
        let mut values = vec![0.0; cols * rows];
        for (i, j, v) in filled.into_iter().flatten() {
            values[(j - j0) as usize * cols + (i - i0) as usize] = v;
        }
        self.table = Some(NodeTable {
            i0,
            j0,
            cols,
            rows,
            values,
            detached: None,
            attached: None,
        });
        self.windows.iter_mut().for_each(|w| *w = None);
    }

    /// The trend at absolute `qs`: bilinear between its values on a lattice of spacing
    /// `step` anchored at the lattice corner (the same nodes for every tile, so tiles
    /// agree). The trend is smooth at that scale — interpolation error at most
    /// `step² / 8` times its curvature, about `sd / 512` for the SE kernel — and a tile's
    /// 10 cm cells then need one node per few dozen cells. Nodes are evaluated in chunks
    /// of [`LATTICE_CHUNK`]² ([`CoarseField::fill_chunk`]); a node's value depends on its
    /// position alone, never on which chunk or tile asked for it.
    ///
    /// Queries spread far wider than their number needs (a few far from the rest) are
    /// evaluated chunk by chunk instead of over one box holding them all.
    ///
    /// Fails only where the table is detached and its source fails (or was never attached).
    pub(super) fn at_all(&self, qs: &[Xy]) -> Result<Vec<f64>, ModelError> {
        if qs.is_empty() {
            return Ok(Vec::new());
        }
        // Lattice coordinates, clamped to a range no map reaches (the plane continues).
        let bound = LATTICE_MAX_COORDINATE;
        let cells: Vec<LatticeCell> = qs
            .iter()
            .map(|&q| {
                let (u, v) = (
                    ((q[0] - self.origin[0] - self.corner[0]) / self.step).clamp(-bound, bound),
                    ((q[1] - self.origin[1] - self.corner[1]) / self.step).clamp(-bound, bound),
                );
                let (u, v) = (
                    if u.is_nan() { 0.0 } else { u },
                    if v.is_nan() { 0.0 } else { v },
                );
                let (i, j) = (u.floor(), v.floor());
                ((i as i64, j as i64), (u - i, v - j))
            })
            .collect();
        let (mut i_lo, mut i_hi, mut j_lo, mut j_hi) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for &((i, j), _) in &cells {
            (i_lo, i_hi, j_lo, j_hi) = (i_lo.min(i), i_hi.max(i + 1), j_lo.min(j), j_hi.max(j + 1));
        }
        let box_nodes = (i_hi - i_lo + 1) as f64 * (j_hi - j_lo + 1) as f64;
        if box_nodes > (LATTICE_NODES_PER_QUERY * qs.len()).max(LATTICE_MIN_BOX) as f64 {
            let chunk = LATTICE_CHUNK as i64;
            let mut groups: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
            for (k, &((i, j), _)) in cells.iter().enumerate() {
                groups
                    .entry((j.div_euclid(chunk), i.div_euclid(chunk)))
                    .or_default()
                    .push(k);
            }
            let mut out = vec![0.0; qs.len()];
            for members in groups.values() {
                let group: Vec<LatticeCell> = members.iter().map(|&k| cells[k]).collect();
                for (&k, v) in members.iter().zip(self.at_all_in_box(&group)?) {
                    out[k] = v;
                }
            }
            return Ok(out);
        }
        self.at_all_in_box(&cells)
    }

    /// [`CoarseField::at_all`] at queries given as lattice cells, over the bounding box
    /// of their nodes.
    fn at_all_in_box(&self, cells: &[LatticeCell]) -> Result<Vec<f64>, ModelError> {
        // Nodes and chunks as dense arrays over the queries' bounding box of nodes (a
        // tile's: one node per few dozen cells).
        let (mut i_lo, mut i_hi, mut j_lo, mut j_hi) = (i64::MAX, i64::MIN, i64::MAX, i64::MIN);
        for &((i, j), _) in cells {
            (i_lo, i_hi, j_lo, j_hi) = (i_lo.min(i), i_hi.max(i + 1), j_lo.min(j), j_hi.max(j + 1));
        }
        let node_cols = (i_hi - i_lo + 1) as usize;
        let node_at = |i: i64, j: i64| (j - j_lo) as usize * node_cols + (i - i_lo) as usize;
        let chunk_size = LATTICE_CHUNK as i64;
        let (ci_lo, cj_lo) = (i_lo.div_euclid(chunk_size), j_lo.div_euclid(chunk_size));
        let chunk_cols = (i_hi.div_euclid(chunk_size) - ci_lo + 1) as usize;
        let chunk_rows = (j_hi.div_euclid(chunk_size) - cj_lo + 1) as usize;
        // The bounding box of the nodes each chunk must provide.
        let mut chunks: Vec<Option<[i64; 4]>> = vec![None; chunk_cols * chunk_rows];
        for &((i, j), _) in cells {
            for (ni, nj) in [(i, j), (i + 1, j), (i, j + 1), (i + 1, j + 1)] {
                let c = (nj.div_euclid(chunk_size) - cj_lo) as usize * chunk_cols
                    + (ni.div_euclid(chunk_size) - ci_lo) as usize;
                let b = chunks[c].get_or_insert([ni, ni, nj, nj]);
                *b = [b[0].min(ni), b[1].max(ni), b[2].min(nj), b[3].max(nj)];
            }
        }
        let mut nodes = vec![f64::NAN; node_cols * (j_hi - j_lo + 1) as usize];
        for &[a0, a1, b0, b1] in chunks.iter().flatten() {
            let tabulated = self
                .table
                .as_ref()
                .filter(|t| t.holds(a0, b0) && t.holds(a1, b1));
            let mut put = |i: i64, j: i64, value: f64| nodes[node_at(i, j)] = value;
            match tabulated {
                Some(t) => t.read([a0, a1, b0, b1], &mut put)?,
                None => self.fill_chunk([a0, a1, b0, b1], &mut put),
            }
        }
        Ok(cells
            .iter()
            .map(|&((i, j), (tu, tv))| {
                let n = |a, b| nodes[node_at(i + a, j + b)];
                (1.0 - tv) * ((1.0 - tu) * n(0, 0) + tu * n(1, 0))
                    + tv * ((1.0 - tu) * n(0, 1) + tu * n(1, 1))
            })
            .collect())
    }

    /// The detached table's node count and hash, if the table is detached.
    pub(super) fn detached_table(&self) -> Option<DetachedTable> {
        let t = self.table.as_ref()?;
        t.detached.map(|hash| DetachedTable {
            count: t.len() as u64,
            cols: t.cols,
            hash,
        })
    }

    /// The detached table's values, read from `source` (which must hold as many).
    pub(super) fn attach_table(&mut self, source: Arc<dyn TrendNodes>) -> Result<(), ModelError> {
        match self.table.as_mut() {
            Some(t) if t.detached.is_some() && t.len() == source.len() => {
                t.attached = Some(source);
                Ok(())
            }
            Some(t) if t.detached.is_some() => Err(ModelError::Table(format!(
                "{} nodes, the model detached {}",
                source.len(),
                t.len()
            ))),
            _ => Err(ModelError::Table(
                "the model holds no detached trend table".into(),
            )),
        }
    }

    /// The trend at lattice nodes `i0..=i1` x `j0..=j1`: each window that weighs on some of
    /// them is evaluated on those at once ([`CoarseTrend::on_lattice`]), then every node
    /// sums its windows by their ramp weights in a fixed order.
    pub(super) fn fill_chunk(
        &self,
        [i0, i1, j0, j1]: [i64; 4],
        node: &mut dyn FnMut(i64, i64, f64),
    ) {
        // Node positions in the knots' frame, relative to the lattice corner.
        let us: Vec<f64> = (i0..=i1).map(|i| i as f64 * self.step).collect();
        let vs: Vec<f64> = (j0..=j1).map(|j| j as f64 * self.step).collect();
        let local = |t: f64, k: usize| self.corner[k] + t;
        let wx: Vec<_> = us
            .iter()
            .map(|&u| ramp_weights(u, self.cols, self.size, self.ramp))
            .collect();
        let wy: Vec<_> = vs
            .iter()
            .map(|&v| ramp_weights(v, self.rows, self.size, self.ramp))
            .collect();
        // Each lattice column (row) of windows weighs on an interval of the box's columns
        // (rows); a window is evaluated on its own part of the box only.
        let spans = |weights: &[[(usize, f64); 2]]| {
            let mut span: BTreeMap<usize, (usize, usize)> = BTreeMap::new();
            for (a, w) in weights.iter().enumerate() {
                for &(k, _) in w.iter().filter(|w| w.1 > 0.0) {
                    let e = span.entry(k).or_insert((a, a));
                    *e = (e.0.min(a), e.1.max(a));
                }
            }
            span
        };
        let (col_spans, row_spans) = (spans(&wx), spans(&wy));
        let (lu, lv): (Vec<f64>, Vec<f64>) = (
            us.iter().map(|&u| local(u, 0)).collect(),
            vs.iter().map(|&v| local(v, 1)).collect(),
        );
        // Window -> (first column, first row, width, values row-major).
        let mut values: HashMap<usize, (usize, usize, usize, Vec<f64>)> = HashMap::new();
        for (&r, &(b0, b1)) in &row_spans {
            for (&c, &(a0, a1)) in &col_spans {
                let (su, sv) = (&lu[a0..=a1], &lv[b0..=b1]);
                let grid = match &self.windows[r * self.cols + c] {
                    Some(trend) => trend.on_lattice(su, sv),
                    None => sv
                        .iter()
                        .flat_map(|&v| su.iter().map(move |&u| plane_at(&self.plane, [u, v])))
                        .collect(),
                };
                values.insert(r * self.cols + c, (a0, b0, a1 - a0 + 1, grid));
            }
        }
        for (b, y) in wy.iter().enumerate() {
            for (a, x) in wx.iter().enumerate() {
                let mut sum = 0.0;
                for &(r, vy) in y.iter().filter(|w| w.1 > 0.0) {
                    for &(c, vx) in x.iter().filter(|w| w.1 > 0.0) {
                        let (a0, b0, width, grid) = &values[&(r * self.cols + c)];
                        sum += vx * vy * grid[(b - b0) * width + a - a0];
                    }
                }
                node(i0 + a as i64, j0 + b as i64, sum);
            }
        }
    }

    /// The trend at absolute `q`, exactly.
    #[cfg(test)]
    pub(super) fn exact_at(&self, q: Xy) -> f64 {
        let q = [q[0] - self.origin[0], q[1] - self.origin[1]];
        let wx = ramp_weights(q[0] - self.corner[0], self.cols, self.size, self.ramp);
        let wy = ramp_weights(q[1] - self.corner[1], self.rows, self.size, self.ramp);
        let mut sum = 0.0;
        for &(r, vy) in wy.iter().filter(|w| w.1 > 0.0) {
            for &(c, vx) in wx.iter().filter(|w| w.1 > 0.0) {
                sum += vx
                    * vy
                    * self.windows[r * self.cols + c]
                        .as_ref()
                        .map_or_else(|| plane_at(&self.plane, q), |w| w.at(q));
            }
        }
        sum
    }
}

/// The windows (index, weight) covering coordinate `t` (from the lattice corner) along
/// one axis of `n` windows of side `size`: weight 1 inside a window, ramping linearly
/// from 1 to ½ over the `ramp` before each inner edge, so the weights always sum to 1.
pub(super) fn ramp_weights(t: f64, n: usize, size: f64, ramp: f64) -> [(usize, f64); 2] {
    if n == 1 {
        return [(0, 1.0), (0, 0.0)];
    }
    let k = ((t / size).floor().max(0.0) as usize).min(n - 1);
    let f = t - k as f64 * size;
    if f < ramp && k > 0 {
        let w = 0.5 + 0.5 * f / ramp;
        [(k, w), (k - 1, 1.0 - w)]
    } else if f > size - ramp && k + 1 < n {
        let w = 0.5 + 0.5 * (size - f) / ramp;
        [(k, w), (k + 1, 1.0 - w)]
    } else {
        [(k, 1.0), (k, 0.0)]
    }
}

#[cfg(test)]
mod tests {
    use super::super::table::testing::{HeldNodes, Rows};
    use super::*;

    #[test]
    fn ramp_weights_are_a_partition_of_unity() {
        for i in 0..400 {
            let t = -5.0 + 0.1 * i as f64;
            let w = ramp_weights(t, 3, 10.0, 2.0);
            assert!((w[0].1 + w[1].1 - 1.0).abs() < 1e-12, "t {t}: {w:?}");
            assert!(w.iter().all(|&(k, v)| k < 3 && (0.0..=1.0).contains(&v)));
        }
        // Continuous across an edge: just left and just right of t = 10 both give ½ / ½.
        let (l, r) = (
            ramp_weights(10.0 - 1e-9, 3, 10.0, 2.0),
            ramp_weights(10.0 + 1e-9, 3, 10.0, 2.0),
        );
        assert!((l[0].1 - 0.5).abs() < 1e-6 && (r[0].1 - 0.5).abs() < 1e-6);
    }

    /// Unit signal variance, little noise and an isotropic `length`.
    fn unit_hyper(length: f64) -> SeHyper {
        SeHyper {
            signal_var: 1.0,
            length_scales: [length, length],
            noise_var: 1e-4,
        }
    }

    /// Knots on the integer grid `side x side` with heights `height(x, y)`.
    fn knot_grid(side: usize, height: impl Fn(f64, f64) -> f64) -> (Vec<Xy>, Vec<f64>) {
        (0..side * side)
            .map(|k| {
                let (x, y) = ((k / side) as f64, (k % side) as f64);
                ([x, y], height(x, y))
            })
            .unzip()
    }

    #[test]
    fn a_windowed_coarse_trend_follows_the_single_one() {
        // 3,136 knots (over COARSE_KNOTS) on a smooth surface: the windowed field must stay
        // close to the field conditioned on all knots at once.
        let (knots, z) = knot_grid(56, |x, y| {
            2.0 * (x / 15.0).sin() + (y / 11.0).cos() + 0.01 * x
        });
        let hyper = unit_hyper(6.0);
        let windowed =
            CoarseField::condition([0.0, 0.0], knots.clone(), &z, hyper, 1.0, Par::Seq).unwrap();
        assert!(windowed.windows.len() > 1);
        let single = CoarseTrend::condition(&knots, &z, hyper).unwrap();
        let worst = (0..200)
            .map(|k| [3.0 + 0.25 * k as f64, 5.0 + 0.23 * k as f64])
            .map(|q| (windowed.exact_at(q) - single.at(q)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.002, "windowed vs single: {worst}");
        // At the lattice nodes, across window edges and chunks, the separable evaluation
        // is the exact sum (up to the knots beyond 6 length-scales that `exact_at`
        // leaves out); a subset of the queries gets the same bits.
        let nodes: Vec<Xy> = (0..400)
            .map(|k| {
                let (i, j) = ((k % 20) * 7 + 3, (k / 20) * 7 + 1);
                let at = |t: usize, c: usize| windowed.corner[c] + t as f64 * windowed.step;
                [at(i, 0), at(j, 1)]
            })
            .collect();
        let lattice = windowed.at_all(&nodes).unwrap();
        let worst = nodes
            .iter()
            .zip(&lattice)
            .map(|(&q, v)| (v - windowed.exact_at(q)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "lattice vs exact at the nodes: {worst:e}");
        assert_eq!(
            windowed.at_all(&nodes[150..170]).unwrap(),
            lattice[150..170]
        );
    }

    #[test]
    fn the_tabulated_trend_is_the_same_bits_and_the_plane_beyond() {
        let (knots, z) = knot_grid(56, |x, y| 2.0 * (x / 15.0).sin() + (y / 11.0).cos());
        let hyper = unit_hyper(6.0);
        let field =
            || CoarseField::condition([10.0, 20.0], knots.clone(), &z, hyper, 1.0, Par::Seq);
        let (windowed, mut tabulated) = (field().unwrap(), field().unwrap());
        tabulated.tabulate([12.0, 25.0], [60.0, 70.0], Par::rayon(2));
        assert!(tabulated.table.is_some() && tabulated.windows.iter().all(Option::is_none));
        // A tile's worth of cells, a scatter over the box and single queries on its edges.
        let mut qs: Vec<Xy> = (0..900)
            .map(|k| [30.0 + 0.1 * (k % 30) as f64, 40.0 + 0.1 * (k / 30) as f64])
            .collect();
        qs.extend((0..300).map(|k| [12.0 + 0.16 * k as f64, 70.0 - 0.15 * k as f64]));
        assert_eq!(
            tabulated.at_all(&qs).unwrap(),
            windowed.at_all(&qs).unwrap()
        );
        for q in [[12.0, 25.0], [60.0, 70.0], [12.0, 70.0]] {
            assert_eq!(
                tabulated.at_all(&[q]).unwrap(),
                windowed.at_all(&[q]).unwrap(),
                "{q:?}"
            );
        }
        let beyond = [200.0, 300.0];
        let plane = plane_at(&tabulated.plane, [beyond[0] - 10.0, beyond[1] - 20.0]);
        assert!((tabulated.at_all(&[beyond]).unwrap()[0] - plane).abs() < 1e-9);
        // More nodes than the windows' knots: the windows are kept.
        let mut wide = field().unwrap();
        wide.tabulate([-5e3, -5e3], [5e3, 5e3], Par::Seq);
        assert!(wide.table.is_none() && wide.windows.iter().any(Option::is_some));
        // Conditioned a few window rows at a time while tabulating: the same table, and
        // where no table is made, the same windows.
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for par in [Par::Seq, Par::rayon(2)] {
            let rowwise = |lo, hi, keep: Option<&mut dyn KeepTable>| {
                CoarseField::condition_tabulated(
                    [10.0, 20.0],
                    knots.clone(),
                    &z,
                    hyper,
                    1.0,
                    lo,
                    hi,
                    par,
                    keep,
                )
                .unwrap()
            };
            let banded = rowwise([12.0, 25.0], [60.0, 70.0], None);
            let (a, b) = (
                banded.table.as_ref().unwrap(),
                tabulated.table.as_ref().unwrap(),
            );
            assert_eq!((a.i0, a.j0, a.cols, a.rows), (b.i0, b.j0, b.cols, b.rows));
            assert_eq!(bits(&a.values), bits(&b.values));
            assert!(banded.windows.iter().all(Option::is_none));
            // Detached: the same values handed to the keeper, row by row, and none held;
            // read back by rectangle, the same trend.
            let mut keeper = Rows(Vec::new(), 0);
            let mut detached = rowwise([12.0, 25.0], [60.0, 70.0], Some(&mut keeper));
            assert!(keeper.1 > 1, "handed over in more than one run");
            assert_eq!(bits(&keeper.0), bits(&b.values));
            assert!(detached.table.as_ref().unwrap().values.is_empty());
            assert!(matches!(detached.at_all(&qs), Err(ModelError::Table(_))));
            let d = detached.detached_table().unwrap();
            assert_eq!(
                (d.count, d.cols, d.hash),
                (b.values.len() as u64, b.cols, 7)
            );
            detached
                .attach_table(Arc::new(HeldNodes(keeper.0.clone(), b.cols)))
                .unwrap();
            assert_eq!(
                bits(&detached.at_all(&qs).unwrap()),
                bits(&tabulated.at_all(&qs).unwrap())
            );
            let kept = rowwise([-5e3, -5e3], [5e3, 5e3], None);
            assert!(kept.table.is_none());
            assert_eq!(
                bits(&kept.at_all(&qs).unwrap()),
                bits(&windowed.at_all(&qs).unwrap())
            );
        }
    }

    #[test]
    fn the_interpolated_trend_is_close_and_does_not_depend_on_the_query_set() {
        let (knots, z) = knot_grid(30, |x, y| 2.0 * (x / 5.0).sin() + (y / 4.0).cos());
        let hyper = unit_hyper(3.0);
        let field =
            CoarseField::condition([10.0, 20.0], knots.clone(), &z, hyper, 1.0, Par::Seq).unwrap();
        let qs: Vec<Xy> = (0..500)
            .map(|k| [12.0 + 0.051 * k as f64, 21.0 + 0.047 * k as f64])
            .collect();
        let all = field.at_all(&qs).unwrap();
        let worst = qs
            .iter()
            .zip(&all)
            .map(|(&q, v)| (v - field.exact_at(q)).abs())
            .fold(0.0, f64::max);
        assert!(
            worst > 0.0 && worst < 1.0 / 512.0,
            "interpolation error {worst}"
        );
        // A tile asks for a subset: the same values, bit for bit.
        assert_eq!(field.at_all(&qs[100..140]).unwrap(), all[100..140]);
    }
}
