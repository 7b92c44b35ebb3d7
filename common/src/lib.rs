//! `mantm-common`: everything the actor, the learner and the HTP share, with no deep-learning
//! framework and no wire format.
//!
//! Layers, each module importing only from layers before it (checked by
//! `tests/tests/module_layers.rs`):
//!
//! 1. `names`, `grid`, `geometry`, `hash`, `hungarian`, `distinct`, `kmeans`, `routing` (leaves)
//! 2. `floorplan`, `space`, `raycast`
//! 3. `sensor` → `mapping`, `fmm`, `metrics`
//! 4. `sim` (uses `mapping` for the team's maps) → `frontier`
//! 5. `topo` → `policy` → `planners` → `episodes`, `render`
//!
//! Nothing here does network IO; only the `floorplan` loaders and `render` touch files.
//!
//! | module | holds |
//! |---|---|
//! | [`names`] | `cli_names!`: the command-line names of rules and networks |
//! | [`grid`] | the 5 cm grid, cells and metres |
//! | [`geometry`] | planar poses and relative motions |
//! | [`hash`] | stable episode fingerprints |
//! | [`hungarian`] | minimum-cost assignment (Hungarian algorithm) |
//! | [`distinct`] | per-agent region draws conditioned on distinct regions |
//! | [`kmeans`] | k-means with k-means++ seeding on cells |
//! | [`routing`] | min-max team routing (the multi-agent open TSP) |
//! | [`floorplan`] | plan loading (HouseExpo PNG/JSON, ROS), bundled and procedural plans |
//! | [`space`] | robot configuration space and explorable area |
//! | [`raycast`] | exact grid ray traversal |
//! | [`sensor`] | the depth fan and its ray casting |
//! | [`mapping`] | per-agent and merged occupancy maps |
//! | [`fmm`] | Fast Marching geodesic distance fields |
//! | [`metrics`] | Steps, Coverage, Mutual Overlap |
//! | [`sim`] | the multi-agent simulator: noise, motion, spawn, episodes |
//! | [`frontier`] | frontier cells and clusters of a map (for planners and ghost pruning) |
//! | [`topo`] | the topological map: main nodes, ghost nodes, place descriptors |
//! | [`policy`] | the action-policy trait and map-free policies (random, scripted walker) |
//! | [`planners`] | the global-planner trait, frontier baselines, the FMM local planner, `Explorer` |
//! | [`episodes`] | seeded episodes run in parallel, and their summaries |
//! | [`render`] | PNG pictures of episodes (feature `render`) |

#![warn(missing_docs)]

pub mod distinct;
pub mod episodes;
pub mod floorplan;
pub mod fmm;
pub mod frontier;
pub mod geometry;
pub mod grid;
pub mod hash;
pub mod hungarian;
pub mod kmeans;
pub mod mapping;
pub mod metrics;
pub mod names;
pub mod planners;
pub mod policy;
pub mod raycast;
pub mod routing;
#[cfg(feature = "render")]
pub mod render;
pub mod sensor;
pub mod sim;
pub mod space;
pub mod topo;
