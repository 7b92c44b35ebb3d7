//! `mantm-common`: everything the actor and the learner share.
//!
//! Data flows `floorplan` → `sim` (which uses `space`, `raycast`, `mapping`, `metrics`) →
//! `policy` → back to `sim`; `render` draws an episode. Nothing here does network IO or knows a
//! wire format; only the loaders and `render` touch files.
//!
//! | module | holds |
//! |---|---|
//! | [`grid`] | the 5 cm grid, cells and metres |
//! | [`geometry`] | planar poses and relative motions |
//! | [`floorplan`] | plan loading (HouseExpo PNG/JSON, ROS), bundled and procedural plans |
//! | [`space`] | robot configuration space and explorable area |
//! | [`raycast`] | exact grid ray traversal |
//! | [`fmm`] | Fast Marching geodesic distance fields |
//! | [`sim`] | the multi-agent simulator: noise, motion, depth, spawn, episodes |
//! | [`mapping`] | per-agent and merged occupancy maps |
//! | [`frontier`] | frontier cells and clusters of a map (for planners and ghost pruning) |
//! | [`metrics`] | Steps, Coverage, Mutual Overlap |
//! | [`planners`] | frontier baselines, the FMM local planner, `Explorer` |
//! | [`policy`] | action policies that need no map reasoning (random, scripted walker) |
//! | [`batch`] | parallel batches of episodes and their summaries |
//! | [`topo`] | the topological map: main nodes, ghost nodes, place descriptors |
//! | [`rl`] | rewards, advantages and HTP rollouts for training |
//! | [`render`] | PNG pictures of episodes |
//! | [`hash`] | stable episode fingerprints |
//! | [`htp`] | the Hierarchical Topological Planner network (burn) and its planner |

#![warn(missing_docs)]

pub mod batch;
pub mod floorplan;
pub mod fmm;
pub mod frontier;
pub mod geometry;
pub mod grid;
pub mod hash;
pub mod htp;
pub mod mapping;
pub mod metrics;
pub mod planners;
pub mod policy;
pub mod raycast;
pub mod render;
pub mod rl;
pub mod sim;
pub mod space;
pub mod topo;
