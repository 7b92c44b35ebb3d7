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
mod load;
mod plan;
pub mod procedural;
pub mod resample;
pub mod ros;

pub use error::FloorPlanError;
pub use load::{load_path, load_paths};
pub use plan::{DEFAULT_MARGIN_CELLS, DEFAULT_MAX_SIDE_M, FloorPlan, LoadOptions};
