//! PNG pictures of an episode: the ground-truth plan, what the team explored (ground truth) and
//! mapped (merged belief map), each agent's true trajectory in its own colour, and coverage over
//! time as a small plot with the paper's metrics.

use crate::grid::Cell;
use crate::sim::Env;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};
use std::path::Path;
use std::sync::Once;

/// Font used for all text (DejaVu Sans, bundled with its license in `common/assets/`).
static FONT_TTF: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER_FONT: Once = Once::new();

/// Height of the coverage plot under the map, pixels.
const PLOT_HEIGHT_PX: u32 = 240;
/// The map is scaled so that its longer side is about this many pixels.
const TARGET_MAP_SIDE_PX: usize = 1000;

/// Agent colours, in agent order.
pub const AGENT_COLOURS: [RGBColor; 8] = [
    RGBColor(220, 40, 40),
    RGBColor(30, 150, 50),
    RGBColor(40, 90, 220),
    RGBColor(240, 140, 0),
    RGBColor(150, 50, 180),
    RGBColor(0, 170, 190),
    RGBColor(220, 60, 160),
    RGBColor(120, 80, 40),
];

const WALL_UNMAPPED: [u8; 3] = [150, 150, 150];
const WALL_MAPPED: [u8; 3] = [25, 25, 25];
const FREE_UNSEEN: [u8; 3] = [250, 250, 250];
const FREE_SEEN: [u8; 3] = [190, 215, 245];
const COLLISION: [u8; 3] = [255, 170, 60];
const OUTSIDE: [u8; 3] = [90, 90, 90];

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Drawing failed.
    #[error("drawing failed: {0}")]
    Draw(String),
    /// The PNG could not be encoded or written.
    #[error("{path}: cannot write PNG: {reason}")]
    Write {
        /// Output path.
        path: String,
        /// Encoder or IO message.
        reason: String,
    },
}

fn draw_err<E: std::fmt::Display>(e: E) -> RenderError {
    RenderError::Draw(e.to_string())
}

/// Extra marks drawn over the map (planners add their goals and frontiers here).
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// Cells drawn as small dots (e.g. frontier cells), in their colour.
    pub dots: Vec<(Cell, RGBColor)>,
    /// Cells drawn as crosses (e.g. the current global goals), in their colour.
    pub crosses: Vec<(Cell, RGBColor)>,
    /// Graph nodes: cell, colour, and whether the marker is filled (main) or hollow (ghost).
    pub nodes: Vec<(Cell, RGBColor, bool)>,
    /// Graph edges between two cells.
    pub edges: Vec<(Cell, Cell)>,
}

impl Overlay {
    /// Adds a topological map: links in grey, main nodes filled navy, ghosts hollow purple.
    pub fn add_topo(&mut self, topo: &crate::topo::TopoMap) {
        let cell = |p: (f64, f64)| Cell::from_metres(p.0, p.1);
        let main_pos = |i| match &topo.graph()[i] {
            crate::topo::TopoNode::Main(m) => m.pos_m,
            crate::topo::TopoNode::Ghost(g) => g.pos_m,
        };
        for (a, b, _) in topo.main_edges() {
            self.edges.push((cell(main_pos(a)), cell(main_pos(b))));
        }
        for (_, m) in topo.main_nodes() {
            self.nodes.push((cell(m.pos_m), RGBColor(20, 30, 110), true));
        }
        for (_, g) in topo.ghosts() {
            self.edges.push((cell(main_pos(g.parent)), cell(g.pos_m)));
            self.nodes.push((cell(g.pos_m), RGBColor(150, 40, 200), false));
        }
    }
}

impl Overlay {
    /// What a planner-driven episode shows: the team's topological map (when the planner keeps
    /// one), the merged map's frontier cells in orange, and each agent's current goal as a cross.
    pub fn of_explorer(env: &Env, explorer: &crate::planners::Explorer) -> Self {
        let mut overlay = Self::default();
        if let Some(topo) = explorer.topo_map() {
            overlay.add_topo(topo);
        }
        for cluster in crate::frontier::clusters(env.maps().merged()) {
            overlay.dots.extend(cluster.cells.iter().map(|&c| (c, RGBColor(255, 120, 0))));
        }
        for (i, goal) in explorer.goals().iter().enumerate() {
            if let Some(g) = goal {
                overlay.crosses.push((*g, AGENT_COLOURS[i % AGENT_COLOURS.len()]));
            }
        }
        overlay
    }
}

/// Registers the bundled font for all plotters text (idempotent).
pub fn register_fonts() {
    REGISTER_FONT.call_once(|| {
        // The bundled font is valid; a failure would only lose text, never pixels.
        let _ = register_font("sans-serif", FontStyle::Normal, FONT_TTF);
    });
}

/// Pixels per cell so the longer side is near [`TARGET_MAP_SIDE_PX`], at least 1.
fn scale_for(width: usize, height: usize) -> usize {
    (TARGET_MAP_SIDE_PX / width.max(height).max(1)).max(1)
}

/// Renders `env` (its state now) to an RGB buffer; returns `(width, height, pixels)`.
pub fn render_rgb(env: &Env, title: &str, overlay: &Overlay) -> Result<(u32, u32, Vec<u8>), RenderError> {
    register_fonts();
    let free = env.space().plan().free();
    let (gw, gh) = (free.width(), free.height());
    let scale = scale_for(gw, gh);
    let (map_w, map_h) = ((gw * scale) as u32, (gh * scale) as u32);
    let (width, height) = (map_w.max(900), map_h + PLOT_HEIGHT_PX);
    let mut buf = vec![255u8; (width * height * 3) as usize];
    paint_cells(env, scale, width as usize, &mut buf);
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        let (map_area, plot_area) = root.split_vertically(map_h);
        draw_trajectories(env, scale, &map_area)?;
        draw_overlay(overlay, scale, &map_area)?;
        draw_coverage_plot(env, title, &plot_area)?;
        root.present().map_err(draw_err)?;
    }
    Ok((width, height, buf))
}

/// The title of an episode's picture: the plan's short name, team size, seed and policy.
pub fn episode_title(env: &Env, seed: u64, policy: &str) -> String {
    let short: String = env.space().plan().name().chars().take(8).collect();
    format!("{short} · {} agents · seed {seed} · {policy}", env.config().n_agents)
}

/// Renders `env` to PNG bytes in memory (the learner's dashboard serves them).
pub fn render_png_bytes(env: &Env, title: &str, overlay: &Overlay) -> Result<Vec<u8>, RenderError> {
    let (w, h, buf) = render_rgb(env, title, overlay)?;
    let write_err = |reason: String| RenderError::Write { path: "(memory)".into(), reason };
    let image = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| write_err("buffer size mismatch".into()))?;
    let mut png = Vec::new();
    image.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).map_err(|e| write_err(e.to_string()))?;
    Ok(png)
}

/// Renders `env` to a PNG file.
pub fn render_png(env: &Env, title: &str, overlay: &Overlay, path: &Path) -> Result<(), RenderError> {
    let (w, h, buf) = render_rgb(env, title, overlay)?;
    let write_err = |reason: String| RenderError::Write {
        path: path.display().to_string(),
        reason,
    };
    let image = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| write_err("buffer size mismatch".into()))?;
    image.save(path).map_err(|e| write_err(e.to_string()))
}

fn paint_cells(env: &Env, scale: usize, stride_px: usize, buf: &mut [u8]) {
    let free = env.space().plan().free();
    let merged = env.maps().merged();
    let seen = env.tracker().seen_by();
    let explorable = env.tracker().explorable();
    for (cell, &is_free) in free.iter_cells() {
        let i = cell.row as usize * free.width() + cell.col as usize;
        let colour = if merged.collision().is_set(cell) {
            COLLISION
        } else if !is_free {
            let near_free = crate::grid::NEIGHBOURS_8.iter().any(|&(dr, dc)| free.is_set(cell.offset(dr, dc)));
            if merged.obstacle().is_set(cell) {
                WALL_MAPPED
            } else if near_free {
                WALL_UNMAPPED
            } else {
                OUTSIDE
            }
        } else if seen[i] != 0 || (merged.explored().is_set(cell) && !explorable.is_set(cell)) {
            FREE_SEEN
        } else {
            FREE_UNSEEN
        };
        let (r0, c0) = (cell.row as usize * scale, cell.col as usize * scale);
        for r in r0..r0 + scale {
            for c in c0..c0 + scale {
                let p = (r * stride_px + c) * 3;
                buf[p..p + 3].copy_from_slice(&colour);
            }
        }
    }
}

fn to_px(x_m: f64, y_m: f64, scale: usize) -> (i32, i32) {
    let cell_m = crate::grid::CELL_SIZE_M;
    ((x_m / cell_m * scale as f64) as i32, (y_m / cell_m * scale as f64) as i32)
}

fn draw_trajectories<DB: DrawingBackend>(env: &Env, scale: usize, area: &DrawingArea<DB, plotters::coord::Shift>) -> Result<(), RenderError> {
    let radius = (scale as i32 * 2).max(4);
    for (i, traj) in env.trajectories().iter().enumerate() {
        let colour = AGENT_COLOURS[i % AGENT_COLOURS.len()];
        let points: Vec<(i32, i32)> = traj.iter().map(|p| to_px(p.x_m, p.y_m, scale)).collect();
        area.draw(&PathElement::new(points.clone(), colour.stroke_width(2))).map_err(draw_err)?;
        if let (Some(&start), Some(end_pose)) = (points.first(), traj.last()) {
            area.draw(&Circle::new(start, radius, colour.stroke_width(2))).map_err(draw_err)?;
            let end = to_px(end_pose.x_m, end_pose.y_m, scale);
            area.draw(&Circle::new(end, radius, colour.filled())).map_err(draw_err)?;
            let tip = (
                end.0 + (f64::from(radius) * 2.5 * end_pose.heading_rad.cos()) as i32,
                end.1 + (f64::from(radius) * 2.5 * end_pose.heading_rad.sin()) as i32,
            );
            area.draw(&PathElement::new(vec![end, tip], colour.stroke_width(3))).map_err(draw_err)?;
        }
    }
    Ok(())
}

fn draw_overlay<DB: DrawingBackend>(overlay: &Overlay, scale: usize, area: &DrawingArea<DB, plotters::coord::Shift>) -> Result<(), RenderError> {
    let centre = |cell: Cell| {
        let (x, y) = cell.centre_m();
        to_px(x, y, scale)
    };
    for &(cell, colour) in &overlay.dots {
        area.draw(&Circle::new(centre(cell), (scale as i32).max(1), colour.filled())).map_err(draw_err)?;
    }
    for &(a, b) in &overlay.edges {
        area.draw(&PathElement::new(vec![centre(a), centre(b)], RGBColor(120, 120, 120).stroke_width(1))).map_err(draw_err)?;
    }
    let node_radius = (scale as i32 * 2).max(4);
    for &(cell, colour, filled) in &overlay.nodes {
        let style = if filled { colour.filled() } else { colour.stroke_width(2) };
        area.draw(&Circle::new(centre(cell), node_radius, style)).map_err(draw_err)?;
    }
    for &(cell, colour) in &overlay.crosses {
        area.draw(&Cross::new(centre(cell), (scale as i32 * 3).max(5), colour.stroke_width(3))).map_err(draw_err)?;
    }
    Ok(())
}

fn draw_coverage_plot<DB: DrawingBackend>(env: &Env, title: &str, area: &DrawingArea<DB, plotters::coord::Shift>) -> Result<(), RenderError> {
    let history = env.tracker().history();
    let horizon = env.config().horizon;
    let m = env.metrics();
    let caption = format!(
        "{title} | steps {} | coverage {:.1}% | mutual overlap {:.1}%",
        if m.reached_target { m.steps.to_string() } else { format!("> {}", env.tracker().step()) },
        m.coverage * 100.0,
        m.mutual_overlap * 100.0
    );
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(28)
        .y_label_area_size(44)
        .build_cartesian_2d(0u32..horizon.max(1), 0f64..1f64)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("env step")
        .y_desc("coverage")
        .label_style(("sans-serif", 12))
        .draw()
        .map_err(draw_err)?;
    chart
        .draw_series(LineSeries::new([(0, 0.9), (horizon, 0.9)], RGBColor(160, 160, 160).stroke_width(1)))
        .map_err(draw_err)?;
    chart
        .draw_series(LineSeries::new(
            history.iter().enumerate().map(|(i, &c)| (i as u32 + 1, c)),
            RGBColor(30, 80, 200).stroke_width(2),
        ))
        .map_err(draw_err)?;
    Ok(())
}
