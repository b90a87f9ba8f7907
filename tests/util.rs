use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh directory under the target's temp dir, removed on drop.
pub struct Dir(pub PathBuf);

impl Dir {
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("kerrain-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn kerrain(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kerrain"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run kerrain")
}

/// `kerrain predict --train TRAIN --at AT --out OUT EXTRA...`.
pub fn predict_cmd(train: &Path, at: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "predict",
        "--train",
        s(train),
        "--at",
        s(at),
        "--out",
        s(out),
    ];
    args.extend_from_slice(extra);
    kerrain(&args)
}

pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Parses `x y mean variance` rows of a predict output.
pub fn read_prediction(p: &Path) -> Vec<[f64; 4]> {
    std::fs::read_to_string(p)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|f| f.parse().unwrap()).collect();
            [v[0], v[1], v[2], v[3]]
        })
        .collect()
}
