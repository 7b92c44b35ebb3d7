//! Floor plans: the ground-truth free space an episode runs in, on the 5 cm grid.
//!
//! Use [`load_path`] for anything a user names on the command line (a file or a folder of
//! HouseExpo PNG rasters, HouseExpo JSON polygons or ROS map_server maps), [`bundled::all`] for
//! the default set compiled into the binaries, and [`procedural::generate`] for seeded synthetic
//! plans. Every source ends in [`resample::to_grid`], so one rule (a 5 cm cell is free only if
//! everything it covers is free) keeps thin walls closed whatever the input resolution.

pub mod bundled;
pub mod catalog;
mod error;
pub mod houseexpo;
pub mod procedural;
pub mod resample;
pub mod ros;

pub use error::FloorPlanError;

use crate::grid::{CELL_SIZE_M, Grid};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Default margin of blocked cells added around every loaded plan.
pub const DEFAULT_MARGIN_CELLS: usize = 10;
/// Default largest side of a plan, metres (HouseExpo plans reach about 37 m).
pub const DEFAULT_MAX_SIDE_M: f64 = 100.0;

/// A floor plan on the 5 cm grid: `true` cells are free space, everything else (walls, outside,
/// unknown) is blocked. Construction guarantees at least one free cell.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FloorPlan {
    name: String,
    free: Grid<bool>,
}

impl FloorPlan {
    /// Wraps a free-space grid; `None` when it has no free cell.
    pub fn new(name: impl Into<String>, free: Grid<bool>) -> Option<Self> {
        (free.count_true() > 0).then(|| Self {
            name: name.into(),
            free,
        })
    }

    /// A plan drawn in text: `.` is free, anything else blocked; each character becomes a square
    /// of `cells_per_char` × `cells_per_char` cells. Rows must have equal lengths. Handy for
    /// hand-built test plans whose answers are known.
    pub fn from_ascii(name: &str, rows: &[&str], cells_per_char: usize) -> Option<Self> {
        let width_chars = rows.first()?.chars().count();
        if cells_per_char == 0 || rows.iter().any(|r| r.chars().count() != width_chars) {
            return None;
        }
        let k = cells_per_char;
        let mut free = Grid::filled(width_chars * k, rows.len() * k, false);
        for (r, line) in rows.iter().enumerate() {
            for (c, ch) in line.chars().enumerate() {
                if ch != '.' {
                    continue;
                }
                for dr in 0..k {
                    let start = (r * k + dr) * free.width() + c * k;
                    free.as_mut_slice()[start..start + k].fill(true);
                }
            }
        }
        Self::new(name, free)
    }

    /// The plan's name (file stem, bundled id or procedural seed).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Free-space grid (true = free).
    pub fn free(&self) -> &Grid<bool> {
        &self.free
    }

    /// Free area in square metres.
    pub fn free_area_m2(&self) -> f64 {
        self.free.count_true() as f64 * CELL_SIZE_M * CELL_SIZE_M
    }

    /// Width and height in metres.
    pub fn size_m(&self) -> (f64, f64) {
        (
            self.free.width() as f64 * CELL_SIZE_M,
            self.free.height() as f64 * CELL_SIZE_M,
        )
    }
}

/// Options shared by every loader.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LoadOptions {
    /// Blocked cells added on every side (default 10 = 0.5 m).
    pub margin_cells: usize,
    /// Largest allowed side in metres before the margin (default 100 m); larger plans are rejected.
    pub max_side_m: f64,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self {
            margin_cells: DEFAULT_MARGIN_CELLS,
            max_side_m: DEFAULT_MAX_SIDE_M,
        }
    }
}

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

pub(crate) fn read(path: &Path) -> Result<Vec<u8>, FloorPlanError> {
    std::fs::read(path).map_err(|source| FloorPlanError::Io {
        path: path.to_path_buf(),
        source,
    })
}

fn plan_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}
