//! Which tiles a worker computes: shard `I` of `N` (0-based), from the command line or
//! from the variables batch engines hand each array task, and a deterministic assignment
//! of tiles to shards balanced by points.
//!
//! Engines: Slurm job arrays (`SLURM_ARRAY_TASK_ID`, `SLURM_ARRAY_TASK_COUNT`; the task
//! id is taken relative to `SLURM_ARRAY_TASK_MIN` when set, so `--array=1-4` works too),
//! Kubernetes Indexed Jobs (`JOB_COMPLETION_INDEX`; the count is the manifest's
//! `completions`, given as `--shard-count N` or `KERRAIN_SHARD_COUNT`), AWS Batch array
//! jobs (`AWS_BATCH_JOB_ARRAY_INDEX`, `AWS_BATCH_JOB_ARRAY_SIZE`).

use std::fmt;

use anyhow::{bail, Context, Result};

/// Shard `index` of `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

/// Most shards (array tasks) a job is cut into.
pub const SHARDS_MAX: usize = 1 << 16;

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl Shard {
    /// The whole job as one shard.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    fn new(index: usize, count: usize, from: &str) -> Result<Self> {
        if count == 0 || count > SHARDS_MAX {
            bail!("{from}: {count} shards, need 1..={SHARDS_MAX}");
        }
        if index >= count {
            bail!("{from}: shard {index} of {count} (shards are 0-based, below the count)");
        }
        Ok(Self { index, count })
    }

    /// `I/N` as typed on the command line.
    pub fn parse(text: &str) -> Result<Self> {
        let (i, n) = text
            .split_once('/')
            .with_context(|| format!("--shard: '{text}' is not I/N (e.g. 0/4)"))?;
        let num = |v: &str| -> Result<usize> {
            v.trim()
                .parse()
                .with_context(|| format!("--shard: '{text}': '{v}' is not a count"))
        };
        Self::new(num(i)?, num(n)?, "--shard")
    }

    /// The shard from, in order: `--shard I/N` (`explicit`), then the batch engines'
    /// variables read through `var`; `count` (`--shard-count`) or `KERRAIN_SHARD_COUNT`
    /// gives the count where the engine gives only an index (Kubernetes). Without any, the
    /// whole job.
    pub fn resolve(
        explicit: Option<Shard>,
        count: Option<usize>,
        var: impl Fn(&str) -> Option<String>,
    ) -> Result<Self> {
        if let Some(s) = explicit {
            return Ok(s);
        }
        let number = |name: &str| -> Result<Option<usize>> {
            match var(name) {
                None => Ok(None),
                Some(v) => v
                    .trim()
                    .parse()
                    .map(Some)
                    .with_context(|| format!("{name}='{v}' is not a non-negative integer")),
            }
        };
        let kerrain_count = match count {
            Some(c) => Some(c),
            None => number("KERRAIN_SHARD_COUNT")?,
        };
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let Some(n) = number("SLURM_ARRAY_TASK_COUNT")?.or(kerrain_count) else {
                bail!("SLURM_ARRAY_TASK_ID is set but not SLURM_ARRAY_TASK_COUNT (Slurm 20.11 or later sets it); give --shard-count");
            };
            let Some(i) = id.checked_sub(min) else {
                bail!("SLURM_ARRAY_TASK_ID={id} is below SLURM_ARRAY_TASK_MIN={min}");
            };
            return Self::new(i, n, "SLURM_ARRAY_TASK_ID/SLURM_ARRAY_TASK_COUNT");
        }
        if let Some(i) = number("AWS_BATCH_JOB_ARRAY_INDEX")? {
            let Some(n) = number("AWS_BATCH_JOB_ARRAY_SIZE")?.or(kerrain_count) else {
                bail!("AWS_BATCH_JOB_ARRAY_INDEX is set but not AWS_BATCH_JOB_ARRAY_SIZE; give --shard-count");
            };
            return Self::new(i, n, "AWS_BATCH_JOB_ARRAY_INDEX/AWS_BATCH_JOB_ARRAY_SIZE");
        }
        if let Some(i) = number("JOB_COMPLETION_INDEX")? {
            let Some(n) = kerrain_count else {
                bail!("JOB_COMPLETION_INDEX is set (a Kubernetes Indexed Job) but the shard count is not: give --shard-count N or KERRAIN_SHARD_COUNT=N (the Job's completions)");
            };
            return Self::new(i, n, "JOB_COMPLETION_INDEX/--shard-count");
        }
        match kerrain_count {
            Some(n) => Self::new(0, n, "--shard-count").and_then(|_| {
                bail!("a shard count ({n}) without a shard index: give --shard I/{n} or run under an array job")
            }),
            None => Ok(Self::ALL),
        }
    }

    /// The shard from the process environment (see [`Shard::resolve`]).
    pub fn from_env(explicit: Option<Shard>, count: Option<usize>) -> Result<Self> {
        Self::resolve(explicit, count, |k| std::env::var(k).ok())
    }
}

/// The owner shard of each tile, `weights[t]` its points: the heaviest tiles first, each
/// to the shard with the fewest points so far (lowest index on ties; tiles of equal
/// weight by id). Deterministic: every worker computes the same assignment.
pub fn assign(weights: &[u64], count: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..weights.len()).collect();
    order.sort_by(|&a, &b| weights[b].cmp(&weights[a]).then(a.cmp(&b)));
    let mut load = vec![0u64; count.max(1)];
    let mut owner = vec![0; weights.len()];
    for t in order {
        let s = (0..load.len())
            .min_by_key(|&s| (load[s], s))
            .expect("one shard at least");
        owner[t] = s;
        load[s] += weights[t];
    }
    owner
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(pairs: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn slurm_array_variables_give_the_shard() {
        let s = Shard::resolve(
            None,
            None,
            env(&[
                ("SLURM_ARRAY_TASK_ID", "2"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]),
        )
        .unwrap();
        assert_eq!(s, Shard { index: 2, count: 4 });
        // --array=1-4: ids relative to the minimum.
        let s = Shard::resolve(
            None,
            None,
            env(&[
                ("SLURM_ARRAY_TASK_ID", "4"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]),
        )
        .unwrap();
        assert_eq!(s, Shard { index: 3, count: 4 });
        let e = Shard::resolve(
            None,
            None,
            env(&[
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_COUNT", "4"),
            ]),
        );
        assert!(e.unwrap_err().to_string().contains("shard 5 of 4"));
        let e = Shard::resolve(None, None, env(&[("SLURM_ARRAY_TASK_ID", "x")]));
        assert!(e
            .unwrap_err()
            .to_string()
            .contains("SLURM_ARRAY_TASK_ID='x'"));
    }

    #[test]
    fn kubernetes_indexed_jobs_need_the_count_from_the_flag_or_kerrain_shard_count() {
        let e = Shard::resolve(None, None, env(&[("JOB_COMPLETION_INDEX", "1")]));
        assert!(e.unwrap_err().to_string().contains("--shard-count"));
        let s = Shard::resolve(None, Some(3), env(&[("JOB_COMPLETION_INDEX", "1")])).unwrap();
        assert_eq!(s, Shard { index: 1, count: 3 });
        let s = Shard::resolve(
            None,
            None,
            env(&[("JOB_COMPLETION_INDEX", "0"), ("KERRAIN_SHARD_COUNT", "5")]),
        )
        .unwrap();
        assert_eq!(s, Shard { index: 0, count: 5 });
    }

    #[test]
    fn aws_batch_array_variables_give_the_shard() {
        let s = Shard::resolve(
            None,
            None,
            env(&[
                ("AWS_BATCH_JOB_ARRAY_INDEX", "7"),
                ("AWS_BATCH_JOB_ARRAY_SIZE", "8"),
            ]),
        )
        .unwrap();
        assert_eq!(s, Shard { index: 7, count: 8 });
    }

    #[test]
    fn the_flag_wins_and_nothing_means_the_whole_job() {
        let slurm = env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        let s = Shard::resolve(Some(Shard::parse("1/2").unwrap()), None, slurm).unwrap();
        assert_eq!(s, Shard { index: 1, count: 2 });
        assert_eq!(Shard::resolve(None, None, env(&[])).unwrap(), Shard::ALL);
        assert!(Shard::parse("4/4").is_err());
        assert!(Shard::parse("0/0").is_err());
        assert!(Shard::parse("a/4").is_err());
        assert!(Shard::resolve(None, Some(4), env(&[])).is_err());
    }

    #[test]
    fn the_assignment_is_balanced_and_covers_every_tile_once() {
        let weights: Vec<u64> = (0..40u64).map(|i| (i * 7919) % 1000 + 10).collect();
        let owner = assign(&weights, 4);
        let mut load = [0u64; 4];
        for (t, &s) in owner.iter().enumerate() {
            load[s] += weights[t];
        }
        let mean = load.iter().sum::<u64>() as f64 / 4.0;
        assert!(
            *load.iter().max().unwrap() as f64 / mean <= 1.15,
            "{load:?}"
        );
        assert_eq!(assign(&weights, 4), owner, "deterministic");
        assert!(assign(&weights, 1).iter().all(|&s| s == 0));
    }
}
