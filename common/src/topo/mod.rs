//! The Topological Mapper: main and ghost nodes over the merged metric map ([`graph::TopoMap`])
//! and the place descriptor that decides when a spot is new ([`descriptor`]).

pub mod descriptor;
pub mod graph;
mod nearest;

pub use graph::{GhostKind, GhostNode, MainNode, TopoMap, TopoNode};
pub use nearest::nearest_ghost;
