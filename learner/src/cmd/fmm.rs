//! `mantm fmm`: one Fast Marching solve on a binary PGM map, written as a float32 `.npy`.

use anyhow::{Context, bail, ensure};
use mantm_common::fmm::FmmSolver;
use mantm_common::grid::{CELL_SIZE_M, Cell, Grid};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `mantm fmm`.
#[derive(Debug, clap::Args)]
pub struct FmmArgs {
    /// Binary PGM map: 0 = obstacle, anything else = free. Solved exactly as given.
    #[arg(long)]
    map: PathBuf,
    /// Source cell as `ROW,COL`.
    #[arg(long, value_parser = parse_cell)]
    source: Cell,
    /// Solves to time; the median is printed.
    #[arg(long, default_value_t = 1)]
    repeat: u32,
    /// Grow obstacles by this radius in metres (5 cm cells) before solving.
    #[arg(long)]
    inflate_m: Option<f64>,
    /// Output `.npy` (float32, distances in cells, NaN where unreachable).
    #[arg(long)]
    out: PathBuf,
}

fn parse_cell(s: &str) -> Result<Cell, String> {
    let (r, c) = s.split_once(',').ok_or_else(|| format!("`{s}`: expected ROW,COL"))?;
    let parse = |v: &str| v.trim().parse::<i32>().map_err(|_| format!("`{s}`: `{v}` is not a whole number"));
    Ok(Cell::new(parse(r)?, parse(c)?))
}

/// Reads a PGM into a passable grid (row 0 = the image's first row).
fn read_pgm(path: &Path) -> anyhow::Result<Grid<bool>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    ensure!(bytes.starts_with(b"P5") || bytes.starts_with(b"P2"), "{}: not a PGM file (expected a P5 or P2 header)", path.display());
    let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Pnm)
        .with_context(|| format!("{}: cannot decode PGM", path.display()))?
        .into_luma8();
    let (w, h) = img.dimensions();
    Grid::from_vec(w as usize, h as usize, img.into_raw().into_iter().map(|v| v != 0).collect())
        .with_context(|| format!("{}: pixel buffer does not match its size", path.display()))
}

/// Writes a 2-D float32 array as NumPy `.npy` (format 1.0, little-endian, C order).
pub fn write_npy(path: &Path, grid: &Grid<f32>) -> anyhow::Result<()> {
    let dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, {}), }}", grid.height(), grid.width());
    // Magic (6) + version (2) + header length (2) + header, padded with spaces to a multiple of
    // 64 bytes and ended by a newline.
    let unpadded = 10 + dict.len() + 1;
    let header_len = dict.len() + 1 + (64 - unpadded % 64) % 64;
    let mut out = Vec::with_capacity(10 + header_len + grid.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&u16::try_from(header_len).context("npy header too long")?.to_le_bytes());
    out.extend_from_slice(dict.as_bytes());
    out.resize(10 + header_len - 1, b' ');
    out.push(b'\n');
    for v in grid.as_slice() {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let mut file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    file.write_all(&out).with_context(|| format!("writing {}", path.display()))
}

/// Solves, writes the field and prints `solve_ms=<median>` as the last line.
pub fn run(args: FmmArgs) -> anyhow::Result<()> {
    ensure!(args.repeat >= 1, "--repeat must be at least 1");
    let mut passable = read_pgm(&args.map)?;
    if let Some(r) = args.inflate_m {
        ensure!(r.is_finite() && r >= 0.0, "--inflate-m must be a non-negative number");
        let blocked = passable.map(|&p| !p).dilate_disc(r / CELL_SIZE_M);
        passable = blocked.map(|&b| !b);
    }
    if !passable.contains(args.source) {
        bail!("--source {},{} is outside the {}×{} map", args.source.row, args.source.col, passable.height(), passable.width());
    }
    ensure!(passable.is_set(args.source), "--source {},{} is an obstacle cell", args.source.row, args.source.col);
    let mut solver = FmmSolver::new();
    let mut times = Vec::with_capacity(args.repeat as usize);
    let mut field = None;
    for _ in 0..args.repeat {
        let start = Instant::now();
        let f = solver.solve(&passable, &[args.source]);
        times.push(start.elapsed().as_secs_f64() * 1e3);
        field = Some(f);
    }
    let field = field.context("no solve ran")?;
    let out = field.into_grid().map(|&d| if d.is_finite() { d } else { f32::NAN });
    write_npy(&args.out, &out)?;
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    println!("solve_ms={median:.3}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_parsable() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("a.npy");
        let grid = Grid::from_vec(3, 2, vec![0.0, 1.0, f32::NAN, 2.0, 3.0, 4.5]).expect("shape");
        write_npy(&path, &grid).expect("write");
        let bytes = std::fs::read(&path).expect("read");
        assert_eq!(&bytes[..8], b"\x93NUMPY\x01\x00");
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).expect("ascii");
        assert!(header.contains("'shape': (2, 3)") && header.ends_with('\n'));
        let data: Vec<f32> = bytes[10 + header_len..].chunks(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        assert_eq!(data[5], 4.5);
        assert!(data[2].is_nan());
    }

    #[test]
    fn cell_parser() {
        assert_eq!(parse_cell("3, 4"), Ok(Cell::new(3, 4)));
        assert!(parse_cell("3").is_err());
        assert!(parse_cell("a,4").is_err());
    }
}
