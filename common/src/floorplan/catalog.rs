//! Resolving the plan names users give: files, folders, `bundled`, bundled ids, `proc:<seed>`,
//! `proc-office:<seed>`.

use super::procedural::{ProceduralConfig, generate, office};
use super::{FloorPlan, FloorPlanError, LoadOptions, bundled, load_path};
use std::path::Path;

/// Prefix that names a procedural plan by seed, e.g. `proc:7`.
pub const PROCEDURAL_PREFIX: &str = "proc:";
/// Prefix that names a large procedural office floor by seed, e.g. `proc-office:7`.
pub const OFFICE_PREFIX: &str = "proc-office:";

/// A generator of plans by seed.
type Generator = fn(u64) -> Result<FloorPlan, FloorPlanError>;

/// Each seeded-plan prefix with the generator it names.
const SEEDED: [(&str, Generator); 2] =
    [(PROCEDURAL_PREFIX, |seed| generate(seed, &ProceduralConfig::default())), (OFFICE_PREFIX, office)];

/// Resolves one name: an existing file or folder, `proc:<seed>`, `proc-office:<seed>`,
/// `bundled` (all bundled plans), or a bundled plan id (a unique prefix is enough).
pub fn resolve(name: &str, options: &LoadOptions) -> Result<Vec<FloorPlan>, FloorPlanError> {
    for (prefix, make) in SEEDED {
        let Some(seed) = name.strip_prefix(prefix) else { continue };
        let seed: u64 = seed.parse().map_err(|_| FloorPlanError::UnknownPlan {
            name: name.to_string(),
            known: format!("`{prefix}<seed>` needs a whole-number seed"),
        })?;
        return Ok(vec![make(seed)?]);
    }
    if name == "bundled" {
        return bundled::all(options);
    }
    let path = Path::new(name);
    if path.exists() {
        return load_path(path, options);
    }
    Ok(vec![bundled::by_name(name, options)?])
}

/// Resolves several names in order; an empty list means every bundled plan.
pub fn resolve_all(names: &[String], options: &LoadOptions) -> Result<Vec<FloorPlan>, FloorPlanError> {
    if names.is_empty() {
        return bundled::all(options);
    }
    let mut plans = Vec::new();
    for n in names {
        plans.extend(resolve(n, options)?);
    }
    Ok(plans)
}

/// Resolves a name that must stand for exactly one plan.
pub fn resolve_one(name: &str, options: &LoadOptions) -> Result<FloorPlan, FloorPlanError> {
    let mut plans = resolve(name, options)?;
    if plans.len() != 1 {
        return Err(FloorPlanError::UnknownPlan {
            name: name.to_string(),
            known: format!("it names {} plans; give one file or id", plans.len()),
        });
    }
    Ok(plans.remove(0))
}
