//! Reading model files and TOML errors as one line.

use std::path::Path;

use anyhow::{Context, Result};
use kerrain_model::ModelConfig;

/// The model configuration in `path`, or the defaults. Errors name the file and, from
/// the TOML parser, the line and key.
pub fn load(path: Option<&Path>) -> Result<ModelConfig> {
    let Some(path) = path else {
        return Ok(ModelConfig::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read config", path.display()))?;
    let cfg: ModelConfig = toml::from_str(&text).map_err(|e| toml_error(path, &e))?;
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok(cfg)
}

/// A TOML parse error as one line: the file, then the parser's message (which names the
/// line, column and key) with its line breaks folded.
pub fn toml_error(path: &Path, e: &toml::de::Error) -> anyhow::Error {
    anyhow::anyhow!(
        "{}: {}",
        path.display(),
        e.to_string().replace('\n', " ").trim()
    )
}
