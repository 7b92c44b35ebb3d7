//! The default floor-plan set compiled into the binaries: 8 HouseExpo plans from the `train/`
//! split (see `data/floorplans/README.md` for the choice and `LICENSE` for the notice).

use super::{FloorPlan, FloorPlanError, LoadOptions, houseexpo};
use std::path::Path;

/// One bundled plan: its HouseExpo id, its manifest free area and the PNG bytes.
#[derive(Debug, Clone, Copy)]
pub struct BundledPlan {
    /// HouseExpo house id (the file stem).
    pub id: &'static str,
    /// `free_area_m2` from the dataset manifest (shoelace area of the free region).
    pub manifest_free_area_m2: f64,
    png: &'static [u8],
}

impl BundledPlan {
    /// Decodes the plan onto the 5 cm grid.
    pub fn load(&self, options: &LoadOptions) -> Result<FloorPlan, FloorPlanError> {
        houseexpo::from_png_bytes(self.id, self.png, Path::new(self.id), options)
    }
}

macro_rules! bundled {
    ($($id:literal => $area:literal),* $(,)?) => {
        /// Every bundled plan, sorted by id.
        pub const BUNDLED: &[BundledPlan] = &[
            $(BundledPlan {
                id: $id,
                manifest_free_area_m2: $area,
                png: include_bytes!(concat!("../../../data/floorplans/", $id, ".png")),
            }),*
        ];
    };
}

bundled! {
    "06bc431757c382d508e2559e868c05c6" => 87.10,
    "237f80139e1659ec0232b6c7e6bd3e21" => 114.92,
    "448e9d32c2ac7a1cc43be3ef963b73e8" => 103.57,
    "4e7034e3b1d9ca9ea7abec588c4efffb" => 235.00,
    "61b1d6555f6ba6281deed0bd6fc33571" => 73.13,
    "6a8bc0f27a6c62d83771c958dd6bb618" => 153.61,
    "9179523af98c9b99d054dcc8cb08e678" => 175.45,
    "cd2b548a3c1ffaee6b12e32507e70312" => 207.09,
}

/// Loads every bundled plan.
pub fn all(options: &LoadOptions) -> Result<Vec<FloorPlan>, FloorPlanError> {
    BUNDLED.iter().map(|p| p.load(options)).collect()
}

/// Loads the bundled plan whose id starts with `name` (ids are unique from 6 characters on).
pub fn by_name(name: &str, options: &LoadOptions) -> Result<FloorPlan, FloorPlanError> {
    let matches: Vec<&BundledPlan> = BUNDLED.iter().filter(|p| !name.is_empty() && p.id.starts_with(name)).collect();
    match matches.as_slice() {
        [one] => one.load(options),
        _ => Err(FloorPlanError::UnknownPlan {
            name: name.to_string(),
            known: format!("bundled ids: {}", BUNDLED.iter().map(|p| p.id).collect::<Vec<_>>().join(", ")),
        }),
    }
}
