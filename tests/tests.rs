//! End-to-end tests of the `kerrain` binary and the library crates together.
//! Each test gets its own temporary directory (see `Dir`).

mod cli;
mod cliffs;
mod hostile;
mod paper;
mod run;
mod sparse;
mod util;
mod whole_map;
