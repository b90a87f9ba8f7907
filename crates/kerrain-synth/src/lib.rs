//! Seeded synthetic terrains with known ground truth.
//!
//! [`paper`]: the artificial terrain of the paper's Fig. 2 (Lang et al., RSS 2007).

pub mod campus;
pub mod paper;
pub mod surface;
