//! The coarse trend's values at the lattice nodes over a map ([`NodeTable`]): held in the
//! model, or detached while learning ([`KeepTable`]) and read back by rectangle
//! ([`TrendNodes`]).

use std::ops::Range;
use std::sync::Arc;

use crate::ModelError;

/// The trend at the lattice nodes `i0..i0 + cols` x `j0..j0 + rows`, row-major: held, or
/// detached when learned from a map (its rows handed to a [`KeepTable`] as they are
/// filled, their hash kept) and read by rectangle from a [`TrendNodes`] once attached.
#[derive(serde::Serialize, serde::Deserialize)]
pub(super) struct NodeTable {
    pub(super) i0: i64,
    pub(super) j0: i64,
    pub(super) cols: usize,
    pub(super) rows: usize,
    /// Empty when detached.
    pub(super) values: Vec<f64>,
    /// The hash the keeper gave the detached values.
    pub(super) detached: Option<u64>,
    #[serde(skip)]
    pub(super) attached: Option<Arc<dyn TrendNodes>>,
}

impl NodeTable {
    /// Whether node `(i, j)` lies in the table.
    pub(super) fn holds(&self, i: i64, j: i64) -> bool {
        let inside = |t: i64, t0: i64, n: usize| {
            t.checked_sub(t0)
                .is_some_and(|d| d >= 0 && (d as u64) < n as u64)
        };
        inside(i, self.i0, self.cols) && inside(j, self.j0, self.rows)
    }

    /// Nodes `a0..=a1` x `b0..=b1` (all in the table) handed to `node` row by row.
    pub(super) fn read(
        &self,
        [a0, a1, b0, b1]: [i64; 4],
        node: &mut dyn FnMut(i64, i64, f64),
    ) -> Result<(), ModelError> {
        let cols = (a0 - self.i0) as usize..(a1 - self.i0) as usize + 1;
        let rows = (b0 - self.j0) as usize..(b1 - self.j0) as usize + 1;
        let read;
        let (values, stride, first) = match (self.detached, &self.attached) {
            (None, _) if self.values.len() != self.len() => {
                return Err(ModelError::Table(format!(
                    "{} values held for {} x {} nodes",
                    self.values.len(),
                    self.cols,
                    self.rows
                )))
            }
            (None, _) => (
                &self.values[..],
                self.cols,
                rows.start * self.cols + cols.start,
            ),
            (Some(_), Some(source)) => {
                read = source.rectangle(cols.clone(), rows.clone())?;
                (&read[..], cols.len(), 0)
            }
            (Some(_), None) => {
                return Err(ModelError::Table(
                    "the model's trend table is detached and was not attached".into(),
                ))
            }
        };
        for (b, j) in (b0..=b1).enumerate() {
            let row = &values[first + b * stride..][..cols.len()];
            for (i, &v) in (a0..=a1).zip(row) {
                node(i, j, v);
            }
        }
        Ok(())
    }

    pub(super) fn len(&self) -> usize {
        self.cols.saturating_mul(self.rows)
    }
}

/// A trend table detached from a fit: how many nodes, in rows of how many, and the hash its
/// keeper gave them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DetachedTable {
    pub count: u64,
    pub cols: usize,
    pub hash: u64,
}

/// A detached trend table's values, read back by rectangle
/// ([`crate::GlobalFit::attach_table`]).
pub trait TrendNodes: Send + Sync {
    /// How many nodes there are in all.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The values at columns `cols` of rows `rows`, row by row.
    fn rectangle(&self, cols: Range<usize>, rows: Range<usize>) -> Result<Vec<f64>, ModelError>;
}

/// Takes a trend table's values a run of whole rows at a time, in row order, stores them
/// and, at the end, gives their hash ([`crate::GlobalFit::learn_from_map`]).
pub trait KeepTable {
    fn push(&mut self, values: &[f64]) -> Result<(), ModelError>;
    fn finish(&mut self) -> Result<u64, ModelError>;
}

/// In-memory keepers and sources of a table, for tests.
#[cfg(test)]
pub(super) mod testing {
    use super::*;

    /// Keeps a table's values in memory and counts the runs; their "hash" is 7.
    pub(crate) struct Rows(pub(crate) Vec<f64>, pub(crate) usize);

    impl KeepTable for Rows {
        fn push(&mut self, values: &[f64]) -> Result<(), ModelError> {
            self.0.extend_from_slice(values);
            self.1 += 1;
            Ok(())
        }

        fn finish(&mut self) -> Result<u64, ModelError> {
            Ok(7)
        }
    }

    /// A table's values in memory, in rows of `.1`, read by rectangle.
    pub(crate) struct HeldNodes(pub(crate) Vec<f64>, pub(crate) usize);

    impl TrendNodes for HeldNodes {
        fn len(&self) -> usize {
            self.0.len()
        }

        fn rectangle(
            &self,
            cols: Range<usize>,
            rows: Range<usize>,
        ) -> Result<Vec<f64>, ModelError> {
            Ok(rows
                .flat_map(|r| self.0[r * self.1..][cols.clone()].to_vec())
                .collect())
        }
    }
}
