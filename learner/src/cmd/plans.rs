//! `mantm plans`: lists plans with their size, free and explorable area.

use mantm_common::floorplan::catalog::resolve_all;
use mantm_common::floorplan::LoadOptions;
use mantm_common::sim::{PlanSpace, default_horizon};

/// Arguments of `mantm plans`.
#[derive(Debug, clap::Args)]
pub struct PlansArgs {
    /// Plans: files, folders, bundled ids, `bundled`, `proc:<seed>` or `proc-office:<seed>` (default: all bundled).
    #[arg(long = "maps", num_args = 1..)]
    maps: Vec<String>,
}

/// Prints one line per plan.
pub fn run(args: PlansArgs) -> anyhow::Result<()> {
    let plans = resolve_all(&args.maps, &LoadOptions::default())?;
    println!("{:<34} {:>8} {:>8} {:>10} {:>8}", "plan", "width_m", "height_m", "free_m2", "horizon");
    for plan in plans {
        let (w, h) = plan.size_m();
        let free = plan.free_area_m2();
        let horizon = default_horizon(&plan);
        PlanSpace::new(plan.clone())?;
        println!("{:<34} {w:>8.1} {h:>8.1} {free:>10.1} {horizon:>8}", plan.name());
    }
    Ok(())
}
