//! ROS map_server maps: a `.yaml` that names a `.pgm`/`.png` image and gives its resolution,
//! origin, `negate` and thresholds. Unknown cells are not free. Reading and writing both follow
//! the map_server conventions (image row 0 is the largest y; the origin is the lower-left pixel).

use super::houseexpo::decode_free_raster;
use super::resample;
use super::plan::read;
use super::{FloorPlan, FloorPlanError, LoadOptions};
use crate::grid::{CELL_SIZE_M, Grid};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// map_server's default `occupied_thresh`.
pub const DEFAULT_OCCUPIED_THRESH: f64 = 0.65;
/// map_server's default `free_thresh`.
pub const DEFAULT_FREE_THRESH: f64 = 0.196;

/// How pixel values become occupancy, as in map_server's `mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RosMode {
    /// Free, occupied or unknown by the two thresholds (map_server's default).
    #[default]
    Trinary,
    /// Same thresholds; values in between scale (here: not free).
    Scale,
    /// Values are occupancy percentages; 0..=free_thresh·100 free, over 100 unknown.
    Raw,
}

/// The fields of a map_server YAML this loader uses.
#[derive(Debug, Clone, Deserialize)]
pub struct RosMapYaml {
    /// Image path, relative to the YAML's folder unless absolute.
    pub image: String,
    /// Metres per pixel; must be finite and > 0.
    pub resolution: f64,
    /// World pose of the lower-left pixel: x, y, yaw (yaw is recorded but, as in most of ROS, not
    /// applied).
    pub origin: Vec<f64>,
    /// 1 when white means occupied.
    #[serde(default)]
    pub negate: u8,
    /// Occupancy probability above which a pixel is occupied.
    #[serde(default = "default_occupied")]
    pub occupied_thresh: f64,
    /// Occupancy probability below which a pixel is free.
    #[serde(default = "default_free")]
    pub free_thresh: f64,
    /// Interpretation of pixel values.
    #[serde(default)]
    pub mode: RosMode,
}

fn default_occupied() -> f64 {
    DEFAULT_OCCUPIED_THRESH
}

fn default_free() -> f64 {
    DEFAULT_FREE_THRESH
}

impl RosMapYaml {
    fn validate(&self) -> Result<(), String> {
        if !(self.resolution.is_finite() && self.resolution > 0.0) {
            return Err(format!("resolution must be a positive number, got {}", self.resolution));
        }
        if self.origin.len() != 3 || self.origin.iter().any(|v| !v.is_finite()) {
            return Err("origin must be three finite numbers [x, y, yaw]".into());
        }
        if self.negate > 1 {
            return Err(format!("negate must be 0 or 1, got {}", self.negate));
        }
        let in_unit = |v: f64| (0.0..=1.0).contains(&v);
        if !in_unit(self.free_thresh) || !in_unit(self.occupied_thresh) {
            return Err("thresholds must lie in [0, 1]".into());
        }
        if self.free_thresh > self.occupied_thresh {
            return Err(format!(
                "free_thresh {} is above occupied_thresh {}",
                self.free_thresh, self.occupied_thresh
            ));
        }
        if self.image.trim().is_empty() {
            return Err("image is empty".into());
        }
        Ok(())
    }

    /// True when a pixel grey level means free space under these settings.
    pub fn is_free(&self, value: u8) -> bool {
        match self.mode {
            RosMode::Raw => u32::from(value) <= 100 && f64::from(value) / 100.0 < self.free_thresh,
            RosMode::Trinary | RosMode::Scale => {
                let level = if self.negate == 1 { f64::from(value) } else { 255.0 - f64::from(value) };
                level / 255.0 < self.free_thresh
            }
        }
    }
}

fn parse_yaml(path: &Path) -> Result<RosMapYaml, FloorPlanError> {
    let bytes = read(path)?;
    let yaml_err = |reason: String| FloorPlanError::RosYaml {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::str::from_utf8(&bytes).map_err(|_| yaml_err("not UTF-8 text".into()))?;
    let parsed: RosMapYaml = serde_yaml_ng::from_str(text).map_err(|e| yaml_err(e.to_string()))?;
    parsed.validate().map_err(yaml_err)?;
    Ok(parsed)
}

/// Path of the image a map YAML names, resolved against the YAML's folder.
pub fn image_path_of(yaml_path: &Path) -> Result<PathBuf, FloorPlanError> {
    let parsed = parse_yaml(yaml_path)?;
    Ok(resolve(yaml_path, &parsed.image))
}

fn resolve(yaml_path: &Path, image: &str) -> PathBuf {
    let p = Path::new(image);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        yaml_path.parent().unwrap_or(Path::new(".")).join(p)
    }
}

/// Loads a map_server map into a plan on the 5 cm grid.
pub fn load(yaml_path: &Path, options: &LoadOptions) -> Result<FloorPlan, FloorPlanError> {
    let parsed = parse_yaml(yaml_path)?;
    let image_path = resolve(yaml_path, &parsed.image);
    let bytes = read(&image_path)?;
    let top_first = decode_free_raster(&bytes, &image_path, options, parsed.resolution, |v| parsed.is_free(v))?;
    let (w, h) = (top_first.width(), top_first.height());
    let mut bottom_first = Grid::filled(w, h, false);
    for r in 0..h {
        let src = &top_first.as_slice()[r * w..(r + 1) * w];
        bottom_first.as_mut_slice()[(h - 1 - r) * w..(h - r) * w].copy_from_slice(src);
    }
    let name = yaml_path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| yaml_path.display().to_string());
    resample::to_grid(&name, &bottom_first, parsed.resolution, yaml_path, options)
}

/// Grey level written for free cells (map_server's `map_saver` uses 254).
const FREE_GREY: u8 = 254;
/// Grey level written for blocked cells.
const OCCUPIED_GREY: u8 = 0;

/// Writes a plan as a map_server map: `<yaml_path>` plus a binary PGM beside it, 5 cm per pixel,
/// origin (0, 0, 0), default thresholds.
pub fn save(plan: &FloorPlan, yaml_path: &Path) -> Result<(), FloorPlanError> {
    let io_err = |path: &Path, source: std::io::Error| FloorPlanError::Io {
        path: path.to_path_buf(),
        source,
    };
    let pgm_path = yaml_path.with_extension("pgm");
    let free = plan.free();
    let (w, h) = (free.width(), free.height());
    let mut pixels = Vec::with_capacity(w * h);
    for r in (0..h).rev() {
        pixels.extend(
            free.as_slice()[r * w..(r + 1) * w]
                .iter()
                .map(|&f| if f { FREE_GREY } else { OCCUPIED_GREY }),
        );
    }
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    pgm.extend_from_slice(&pixels);
    std::fs::write(&pgm_path, pgm).map_err(|e| io_err(&pgm_path, e))?;
    let image_name = pgm_path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let yaml = format!(
        "image: {image_name}\nresolution: {CELL_SIZE_M}\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: {DEFAULT_OCCUPIED_THRESH}\nfree_thresh: {DEFAULT_FREE_THRESH}\nmode: trinary\n"
    );
    std::fs::write(yaml_path, yaml).map_err(|e| io_err(yaml_path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn yaml(negate: u8, mode: RosMode) -> RosMapYaml {
        RosMapYaml {
            image: "m.pgm".into(),
            resolution: 0.05,
            origin: vec![0.0, 0.0, 0.0],
            negate,
            occupied_thresh: DEFAULT_OCCUPIED_THRESH,
            free_thresh: DEFAULT_FREE_THRESH,
            mode,
        }
    }

    #[test]
    fn thresholds_follow_map_server() {
        let y = yaml(0, RosMode::Trinary);
        assert!(y.is_free(254));
        assert!(!y.is_free(205), "map_saver's unknown grey is not free");
        assert!(!y.is_free(0));
        let n = yaml(1, RosMode::Trinary);
        assert!(n.is_free(0));
        assert!(!n.is_free(254));
        let raw = yaml(0, RosMode::Raw);
        assert!(raw.is_free(0));
        assert!(!raw.is_free(100));
        assert!(!raw.is_free(255));
    }

    #[test]
    fn validation_rejects_bad_values() {
        let mut y = yaml(0, RosMode::Trinary);
        y.resolution = 0.0;
        assert!(y.validate().is_err());
        let mut y = yaml(0, RosMode::Trinary);
        y.origin = vec![0.0];
        assert!(y.validate().is_err());
        let mut y = yaml(0, RosMode::Trinary);
        y.free_thresh = 0.9;
        assert!(y.validate().is_err());
    }
}
