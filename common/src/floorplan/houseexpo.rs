//! HouseExpo plans: 1 cm PNG rasters (255 = free) and the original JSON polygons (`verts` in
//! metres), both brought onto the 5 cm grid through the same 1 cm raster.

use super::resample::{self, check_size};
use super::{FloorPlan, FloorPlanError, LoadOptions};
use crate::grid::Grid;
use serde::Deserialize;
use std::path::Path;

/// Resolution of HouseExpo rasters: 1 pixel = 1 cm (`meter2pixel = 100` in HouseExpo's
/// `vis_maps.py`).
pub const HOUSEEXPO_PIXEL_M: f64 = 0.01;
/// Blank border HouseExpo's renderer puts around the free region, in pixels (`border_pad`).
pub const HOUSEEXPO_BORDER_PX: usize = 25;
/// Grey level at or above which a raster pixel counts as free.
const FREE_LEVEL: u8 = 128;
/// Most polygon vertices accepted (the self-intersection test is quadratic).
pub const MAX_POLYGON_VERTICES: usize = 10_000;

/// Decodes a HouseExpo PNG raster into a plan.
pub fn from_png_bytes(
    name: &str,
    bytes: &[u8],
    path: &Path,
    options: &LoadOptions,
) -> Result<FloorPlan, FloorPlanError> {
    let free = decode_free_raster(bytes, path, options, HOUSEEXPO_PIXEL_M, |v| v >= FREE_LEVEL)?;
    resample::to_grid(name, &free, HOUSEEXPO_PIXEL_M, path, options)
}

/// Decodes a grey image (any format `image` reads) into a free-pixel grid, row 0 first,
/// refusing images larger than the size limit before allocating their pixels.
pub(crate) fn decode_free_raster(
    bytes: &[u8],
    path: &Path,
    options: &LoadOptions,
    resolution_m: f64,
    is_free: impl Fn(u8) -> bool,
) -> Result<Grid<bool>, FloorPlanError> {
    let image_err = |reason: String| FloorPlanError::Image {
        path: path.to_path_buf(),
        reason,
    };
    let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| image_err(e.to_string()))?;
    if reader.format().is_none() {
        return Err(image_err("unknown image format".into()));
    }
    let mut decoder_reader = reader;
    let max_side_px = (options.max_side_m / resolution_m).ceil() as u32 + 1;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(max_side_px);
    limits.max_image_height = Some(max_side_px);
    decoder_reader.limits(limits);
    let (w, h) = decoder_reader
        .into_dimensions()
        .map_err(|e| image_err(size_or_decode_message(&e)))?;
    check_size(w as usize, h as usize, resolution_m, path, options)?;
    let image = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| image_err(e.to_string()))?
        .decode()
        .map_err(|e| image_err(size_or_decode_message(&e)))?
        .into_luma8();
    let (w, h) = image.dimensions();
    let cells = image.into_raw().into_iter().map(is_free).collect();
    Grid::from_vec(w as usize, h as usize, cells)
        .ok_or_else(|| image_err("pixel buffer does not match the image size".into()))
}

fn size_or_decode_message(e: &image::ImageError) -> String {
    match e {
        image::ImageError::Limits(_) => format!("image larger than the size limit ({e})"),
        other => other.to_string(),
    }
}

/// The JSON layout HouseExpo ships (`verts` is the one closed ring of the free space, metres).
#[derive(Debug, Deserialize)]
struct HouseExpoJson {
    verts: Vec<[f64; 2]>,
}

/// Parses a HouseExpo JSON polygon and rasterises it into a plan.
pub fn from_json_bytes(
    name: &str,
    bytes: &[u8],
    path: &Path,
    options: &LoadOptions,
) -> Result<FloorPlan, FloorPlanError> {
    let poly_err = |reason: String| FloorPlanError::Polygon {
        path: path.to_path_buf(),
        reason,
    };
    let parsed: HouseExpoJson =
        serde_json::from_slice(bytes).map_err(|e| poly_err(format!("invalid JSON: {e}")))?;
    let verts = validate_polygon(&parsed.verts).map_err(poly_err)?;
    let (min_x, min_y, max_x, max_y) = bounds(&verts);
    resample::check_extent(max_x - min_x, max_y - min_y, path, options)?;
    let raster = rasterise_polygon(&verts);
    resample::to_grid(name, &raster, HOUSEEXPO_PIXEL_M, path, options)
}

/// Checks a ring: at least 3 distinct finite vertices, non-zero area, no self-intersection.
/// Returns the ring with consecutive duplicates (and a repeated closing vertex) removed.
pub fn validate_polygon(verts: &[[f64; 2]]) -> Result<Vec<[f64; 2]>, String> {
    if verts.len() > MAX_POLYGON_VERTICES {
        return Err(format!(
            "{} vertices, more than the {MAX_POLYGON_VERTICES} accepted",
            verts.len()
        ));
    }
    if let Some(i) = verts.iter().position(|v| !v[0].is_finite() || !v[1].is_finite()) {
        return Err(format!("vertex {i} is not a finite number"));
    }
    let mut ring: Vec<[f64; 2]> = Vec::with_capacity(verts.len());
    for v in verts {
        if ring.last() != Some(v) {
            ring.push(*v);
        }
    }
    while ring.len() > 1 && ring.first() == ring.last() {
        ring.pop();
    }
    if ring.len() < 3 {
        return Err(format!("{} distinct vertices, need at least 3", ring.len()));
    }
    if let Some((i, j)) = first_self_intersection(&ring) {
        return Err(format!("polygon is self-intersecting (edges {i} and {j} cross)"));
    }
    if shoelace_area_m2(&ring) < 1e-6 {
        return Err("polygon is degenerate (zero area)".into());
    }
    Ok(ring)
}

/// Absolute shoelace area of a ring, square metres.
pub fn shoelace_area_m2(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let a = ring[i];
            let b = ring[(i + 1) % n];
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    twice.abs() / 2.0
}

fn bounds(ring: &[[f64; 2]]) -> (f64, f64, f64, f64) {
    ring.iter().fold(
        (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY),
        |(a, b, c, d), v| (a.min(v[0]), b.min(v[1]), c.max(v[0]), d.max(v[1])),
    )
}

/// Rasterises a validated ring at 1 cm in HouseExpo's layout (a 25 px border, `col` growing with
/// x, `row` with y): a pixel is free when its centre lies inside the ring (even-odd rule).
pub fn rasterise_polygon(ring: &[[f64; 2]]) -> Grid<bool> {
    let (min_x, min_y, max_x, max_y) = bounds(ring);
    let per_m = 1.0 / HOUSEEXPO_PIXEL_M;
    let origin_x = (min_x * per_m).floor() - HOUSEEXPO_BORDER_PX as f64;
    let origin_y = (min_y * per_m).floor() - HOUSEEXPO_BORDER_PX as f64;
    let width = ((max_x * per_m).floor() - origin_x) as usize + HOUSEEXPO_BORDER_PX;
    let height = ((max_y * per_m).floor() - origin_y) as usize + HOUSEEXPO_BORDER_PX;
    let px: Vec<(f64, f64)> = ring
        .iter()
        .map(|v| (v[0] * per_m - origin_x, v[1] * per_m - origin_y))
        .collect();
    let mut grid = Grid::filled(width, height, false);
    let mut crossings: Vec<f64> = Vec::new();
    for row in 0..height {
        let yc = row as f64 + 0.5;
        crossings.clear();
        for i in 0..px.len() {
            let (x0, y0) = px[i];
            let (x1, y1) = px[(i + 1) % px.len()];
            if (y0 <= yc) != (y1 <= yc) {
                crossings.push(x0 + (yc - y0) / (y1 - y0) * (x1 - x0));
            }
        }
        crossings.sort_by(f64::total_cmp);
        let line = &mut grid.as_mut_slice()[row * width..(row + 1) * width];
        for pair in crossings.chunks_exact(2) {
            // Pixel centres c + 0.5 inside [pair[0], pair[1]).
            let start = (pair[0] - 0.5).ceil().max(0.0) as usize;
            let end = ((pair[1] - 0.5).ceil().max(0.0) as usize).min(width);
            if start < end {
                line[start..end].fill(true);
            }
        }
    }
    grid
}

/// Indices of the first two non-adjacent edges that touch or cross, if any.
fn first_self_intersection(ring: &[[f64; 2]]) -> Option<(usize, usize)> {
    let n = ring.len();
    let edge = |i: usize| (ring[i], ring[(i + 1) % n]);
    for i in 0..n {
        let (a, b) = edge(i);
        for j in (i + 1)..n {
            if j == i + 1 || (i == 0 && j == n - 1) {
                continue;
            }
            let (c, d) = edge(j);
            if a[0].max(b[0]) < c[0].min(d[0])
                || c[0].max(d[0]) < a[0].min(b[0])
                || a[1].max(b[1]) < c[1].min(d[1])
                || c[1].max(d[1]) < a[1].min(b[1])
            {
                continue;
            }
            if segments_touch(a, b, c, d) {
                return Some((i, j));
            }
        }
    }
    None
}

fn orient(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
}

fn on_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> bool {
    p[0] >= a[0].min(b[0]) && p[0] <= a[0].max(b[0]) && p[1] >= a[1].min(b[1]) && p[1] <= a[1].max(b[1])
}

fn segments_touch(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let d1 = orient(c, d, a);
    let d2 = orient(c, d, b);
    let d3 = orient(a, b, c);
    let d4 = orient(a, b, d);
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    (d1 == 0.0 && on_segment(c, d, a))
        || (d2 == 0.0 && on_segment(c, d, b))
        || (d3 == 0.0 && on_segment(a, b, c))
        || (d4 == 0.0 && on_segment(a, b, d))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn square_rasterises_to_its_area() {
        let ring = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.5], [0.0, 1.5]];
        let raster = rasterise_polygon(&ring);
        assert_eq!(raster.count_true(), 200 * 150);
    }

    #[test]
    fn bow_tie_is_rejected() {
        let ring = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]];
        let err = validate_polygon(&ring).expect_err("self-intersecting");
        assert!(err.contains("self-intersecting"), "{err}");
    }

    #[test]
    fn degenerate_and_nan_are_rejected() {
        assert!(validate_polygon(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]).is_err());
        assert!(validate_polygon(&[[0.0, 0.0], [f64::NAN, 0.0], [2.0, 1.0]]).is_err());
        assert!(validate_polygon(&[[0.0, 0.0], [1.0, 0.0]]).is_err());
    }
}
