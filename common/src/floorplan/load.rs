//! Plans by file: a file or a folder of HouseExpo PNG rasters, HouseExpo JSON polygons or ROS
//! map_server maps, each dispatched to its loader by extension.

use super::error::FloorPlanError;
use super::plan::{FloorPlan, LoadOptions, read};
use super::{houseexpo, ros};
use std::path::{Path, PathBuf};

/// Loads one plan file, or every plan in a folder (sorted by file name).
///
/// Supported: `.png` (HouseExpo 1 cm raster), `.json` (HouseExpo polygon), `.yaml`/`.yml` (ROS
/// map_server; the image it names is not loaded again on its own when the folder is scanned).
pub fn load_path(path: &Path, options: &LoadOptions) -> Result<Vec<FloorPlan>, FloorPlanError> {
    let meta = std::fs::metadata(path).map_err(|source| FloorPlanError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if !meta.is_dir() {
        return load_file(path, options).map(|p| vec![p]);
    }
    let entries = std::fs::read_dir(path).map_err(|source| FloorPlanError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut files: Vec<PathBuf> = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| FloorPlanError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let p = entry.path();
        if p.is_file() && PlanFormat::of(&p).is_some() {
            files.push(p);
        }
    }
    files.sort();
    let claimed: Vec<PathBuf> = files
        .iter()
        .filter(|p| PlanFormat::of(p) == Some(PlanFormat::RosYaml))
        .filter_map(|p| ros::image_path_of(p).ok())
        .filter_map(|p| p.canonicalize().ok())
        .collect();
    let mut plans = Vec::new();
    for file in files {
        let format = PlanFormat::of(&file);
        let is_claimed = file
            .canonicalize()
            .map(|c| claimed.contains(&c))
            .unwrap_or(false);
        if is_claimed || format == Some(PlanFormat::Pgm) {
            continue;
        }
        plans.push(load_file(&file, options)?);
    }
    if plans.is_empty() {
        return Err(FloorPlanError::Unsupported {
            path: path.to_path_buf(),
            reason: "folder holds no .png, .json or .yaml floor plan".into(),
        });
    }
    Ok(plans)
}

/// Loads each path in turn (files or folders) and concatenates the plans.
pub fn load_paths(paths: &[PathBuf], options: &LoadOptions) -> Result<Vec<FloorPlan>, FloorPlanError> {
    let mut plans = Vec::new();
    for p in paths {
        plans.extend(load_path(p, options)?);
    }
    Ok(plans)
}

/// Recognised plan file kinds, by extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PlanFormat {
    HouseExpoPng,
    HouseExpoJson,
    RosYaml,
    Pgm,
}

impl PlanFormat {
    fn of(path: &Path) -> Option<Self> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(Self::HouseExpoPng),
            "json" => Some(Self::HouseExpoJson),
            "yaml" | "yml" => Some(Self::RosYaml),
            "pgm" => Some(Self::Pgm),
            _ => None,
        }
    }
}

fn load_file(path: &Path, options: &LoadOptions) -> Result<FloorPlan, FloorPlanError> {
    match PlanFormat::of(path) {
        Some(PlanFormat::HouseExpoPng) => {
            let bytes = read(path)?;
            houseexpo::from_png_bytes(&plan_name(path), &bytes, path, options)
        }
        Some(PlanFormat::HouseExpoJson) => {
            let bytes = read(path)?;
            houseexpo::from_json_bytes(&plan_name(path), &bytes, path, options)
        }
        Some(PlanFormat::RosYaml) => ros::load(path, options),
        Some(PlanFormat::Pgm) => Err(FloorPlanError::Unsupported {
            path: path.to_path_buf(),
            reason: "a .pgm needs the ROS map .yaml that gives its resolution; pass the .yaml".into(),
        }),
        None => Err(FloorPlanError::Unsupported {
            path: path.to_path_buf(),
            reason: "expected .png (HouseExpo), .json (HouseExpo) or .yaml (ROS map_server)".into(),
        }),
    }
}

fn plan_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
