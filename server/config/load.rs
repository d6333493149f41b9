//! Loading what the flags name: terrains (built-in names or files), robot descriptions,
//! terrain models and slip-EKF parameters, each refused with a message that says why.

use crate::robot::{RobotDescription, RobotError};
use crate::terrain::{Terrain, TerrainError};
use std::path::Path;
use std::sync::Arc;

/// A configuration the user must fix; the message says how.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Reads and checks a terrain file; a heightmap PNG it names is read from its folder.
pub fn load_terrain_file(path: &Path) -> Result<Terrain, TerrainError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| TerrainError::Io {
        file: file.clone(),
        source,
    })?;
    let dir = path.parent().unwrap_or(Path::new("."));
    Terrain::from_json(&text, &file, &|name| {
        let p = dir.join(name);
        std::fs::read(&p).map_err(|e| format!("cannot open {}: {e}", p.display()))
    })
}

/// Reads a robot description file.
pub fn load_robot_file(path: &Path) -> Result<RobotDescription, RobotError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| RobotError::Io {
        file: file.clone(),
        source,
    })?;
    RobotDescription::from_json(&text, &file)
}

/// Loads a terrain by built-in name or path.
pub fn load_terrain(spec: &str) -> Result<Terrain, ConfigError> {
    let path = Path::new(spec);
    if path.exists() {
        return load_terrain_file(path).map_err(|e| ConfigError(e.to_string()));
    }
    match Terrain::builtin(spec) {
        Some(t) => t.map_err(|e| ConfigError(e.to_string())),
        None => Err(ConfigError(format!(
            "--terrain {spec}: no such file, and not a built-in terrain (built in: {})",
            Terrain::builtin_names().join(", ")
        ))),
    }
}

/// A model option: `off`, a file `read` reads, or (unset) the built-in one; `flag` names
/// the option and `builtin_name` the built-in model in messages.
fn model_option<T>(
    flag: &str,
    arg: Option<&str>,
    read: impl FnOnce(&Path) -> Result<T, String>,
    builtin_name: &str,
    builtin: impl FnOnce() -> Result<T, String>,
) -> Result<Option<Arc<T>>, ConfigError> {
    let model = match arg {
        Some("off") => return Ok(None),
        Some(path) => {
            read(Path::new(path)).map_err(|e| ConfigError(format!("{flag} {path}: {e}")))?
        }
        None => builtin().map_err(|e| ConfigError(format!("{builtin_name}: {e}")))?,
    };
    Ok(Some(Arc::new(model)))
}

/// The terrain model of `--terrain-model`: a file, `off`, or (unset) the built-in one.
/// `flag` names the option in messages.
pub fn load_terrain_model(
    flag: &str,
    arg: Option<&str>,
) -> Result<Option<Arc<crate::classify::TerrainModel>>, ConfigError> {
    use crate::classify::TerrainModel;
    model_option(
        flag,
        arg,
        |p| {
            let text = std::fs::read_to_string(p).map_err(|e| e.to_string())?;
            TerrainModel::from_json(&text).map_err(|e| e.to_string())
        },
        "the built-in terrain model",
        || TerrainModel::builtin().map_err(|e| e.to_string()),
    )
}

/// The traversability network of `flag`: a model file, `off`, or (unset) the shipped one.
pub fn load_traversability_model(
    flag: &str,
    arg: Option<&str>,
) -> Result<Option<Arc<crate::traverse::Model>>, ConfigError> {
    use crate::traverse::Model;
    model_option(
        flag,
        arg,
        |p| {
            let bytes = std::fs::read(p).map_err(|e| e.to_string())?;
            Model::decode(&bytes).map_err(|e| e.to_string())
        },
        "the shipped traversability model",
        || Model::builtin().map_err(|e| e.to_string()),
    )
}

/// Reads an EKF tunables file (`--ekf-config`): JSON with any of `SlipEkfParams`' fields.
pub fn load_ekf(path: Option<&Path>) -> Result<crate::estimate::SlipEkfParams, ConfigError> {
    let Some(path) = path else {
        return Ok(Default::default());
    };
    let shown = path.display();
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError(format!("--ekf-config {shown}: {e}")))?;
    let p: crate::estimate::SlipEkfParams = serde_json::from_str(&text).map_err(|e| {
        ConfigError(format!(
            "--ekf-config {shown}: {e} (expected JSON with any of q_input, r, s0_pose, s0_aug, s0_aug_rate, q_aug, q_aug_rate, rate_decay_s, jump_m, max_dt_s, alpha_range, beta_max)"
        ))
    })?;
    p.check()
        .map_err(|e| ConfigError(format!("--ekf-config {shown}: {e}")))?;
    Ok(p)
}

/// Loads a robot by built-in name or path.
pub fn load_robot(spec: &str) -> Result<RobotDescription, ConfigError> {
    let path = Path::new(spec);
    if path.exists() {
        return load_robot_file(path).map_err(|e| ConfigError(e.to_string()));
    }
    match spec {
        "storm" | "STORM" => Ok(RobotDescription::storm()),
        _ => Err(ConfigError(format!(
            "--robot {spec}: no such file, and not a built-in robot (built in: storm)"
        ))),
    }
}
