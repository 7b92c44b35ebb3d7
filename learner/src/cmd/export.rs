//! `mantm export`: writes a plan as a ROS map_server map (`.yaml` + `.pgm`), optionally centred
//! on a canvas of a fixed size (cropped or padded with obstacle cells).

use anyhow::ensure;
use mantm_common::floorplan::catalog::resolve_one;
use mantm_common::floorplan::{FloorPlan, LoadOptions, ros};
use mantm_common::grid::{Cell, Grid};
use std::path::PathBuf;

/// Arguments of `mantm export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Plan: a file, a bundled id, `proc:<seed>` or `proc-office:<seed>`.
    #[arg(long)]
    plan: String,
    /// Canvas size in cells, `WIDTH,HEIGHT` (default: the plan's own size).
    #[arg(long, value_parser = parse_size)]
    size: Option<(usize, usize)>,
    /// Output `.yaml`; the `.pgm` is written beside it.
    #[arg(long)]
    out: PathBuf,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s.split_once(',').ok_or_else(|| format!("`{s}`: expected WIDTH,HEIGHT"))?;
    let parse = |v: &str| v.trim().parse::<usize>().map_err(|_| format!("`{s}`: `{v}` is not a size"));
    Ok((parse(w)?, parse(h)?))
}

/// Writes the map.
pub fn run(args: ExportArgs) -> anyhow::Result<()> {
    let plan = resolve_one(&args.plan, &LoadOptions::default())?;
    let plan = match args.size {
        None => plan,
        Some((w, h)) => {
            ensure!(w > 0 && h > 0 && w <= 20_000 && h <= 20_000, "--size must be 1..=20000 on each side");
            let src = plan.free();
            let (dr, dc) = ((h as i32 - src.height() as i32) / 2, (w as i32 - src.width() as i32) / 2);
            let mut canvas = Grid::filled(w, h, false);
            for (cell, &f) in src.iter_cells() {
                if let Some(v) = canvas.get_mut(Cell::new(cell.row + dr, cell.col + dc)) {
                    *v = f;
                }
            }
            FloorPlan::new(plan.name(), canvas).ok_or_else(|| anyhow::anyhow!("the canvas holds no free cell of the plan"))?
        }
    };
    ros::save(&plan, &args.out)?;
    tracing::info!(out = %args.out.display(), width = plan.free().width(), height = plan.free().height(), "exported");
    Ok(())
}
