//! Errors from reading, parsing or generating floor plans. All are permanent for a given input.

use std::path::PathBuf;

/// Why a floor plan could not be loaded or built; each names the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum FloorPlanError {
    /// The file could not be read from disk.
    #[error("{path}: cannot read: {source}")]
    Io {
        /// File that failed.
        path: PathBuf,
        /// Underlying IO error.
        source: std::io::Error,
    },
    /// The image could not be decoded (not an image, truncated, unsupported).
    #[error("{path}: not a readable image: {reason}")]
    Image {
        /// File that failed.
        path: PathBuf,
        /// Decoder message.
        reason: String,
    },
    /// A ROS map YAML is malformed, misses keys or has invalid values.
    #[error("{path}: bad ROS map YAML: {reason}")]
    RosYaml {
        /// File that failed.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A HouseExpo JSON polygon is malformed, degenerate or self-intersecting.
    #[error("{path}: bad HouseExpo polygon: {reason}")]
    Polygon {
        /// File that failed.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The plan is larger than the configured limit.
    #[error("{path}: plan is {width_m:.1} m × {height_m:.1} m, over the {limit_m:.1} m limit")]
    TooLarge {
        /// File that failed.
        path: PathBuf,
        /// Width of the plan, metres.
        width_m: f64,
        /// Height of the plan, metres.
        height_m: f64,
        /// Largest allowed side, metres.
        limit_m: f64,
    },
    /// The plan has no free cell on the 5 cm grid.
    #[error("{path}: plan has no free cell at 5 cm resolution")]
    NoFreeSpace {
        /// File that failed.
        path: PathBuf,
    },
    /// The file kind is not one of the supported formats.
    #[error("{path}: unsupported floor-plan file ({reason})")]
    Unsupported {
        /// File that failed.
        path: PathBuf,
        /// What is expected instead.
        reason: String,
    },
    /// A procedural-generator configuration is invalid.
    #[error("invalid procedural plan config: {0}")]
    ProceduralConfig(String),
    /// A plan name was not found among the known plans, or names the wrong number of plans.
    #[error("unknown floor plan `{name}` (not a file, folder, `bundled`, `proc:<seed>`, `proc-office:<seed>` or bundled id); {known}")]
    UnknownPlan {
        /// Name asked for.
        name: String,
        /// Comma-separated known names (possibly shortened).
        known: String,
    },
}
