//! The two worlds of the seed studies: an indoor corridor loop (steering fusion) and an
//! outdoor campus with industrial, parking-lot and off-road regions (environment-aware fusion).

pub mod campus;
pub mod corridor;

use crate::route::{DriveEnv, DriverParams, Route};
use crate::scene::{Cylinder, Material, Scene};

/// Which world to simulate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WorldKind {
    /// Indoor corridors (NetGated setting).
    Corridor,
    /// Outdoor campus (EASF setting).
    Campus,
}

impl WorldKind {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            WorldKind::Corridor => "corridor",
            WorldKind::Campus => "campus",
        }
    }
}

/// A labelled region (campus environment classes).
#[derive(Debug, Clone)]
pub struct Region {
    /// Class name (`industrial`, `parking_lot`, `off_road`).
    pub class: String,
    /// Polygon vertices in the map frame (m), counter-clockwise, not closed.
    pub polygon: Vec<[f64; 2]>,
}

impl Region {
    /// Even-odd point-in-polygon test.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let v = &self.polygon;
        let mut inside = false;
        let mut j = v.len() - 1;
        for i in 0..v.len() {
            let (a, b) = (v[i], v[j]);
            if (a[1] > p[1]) != (b[1] > p[1])
                && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0]
            {
                inside = !inside;
            }
            j = i;
        }
        inside
    }
}

/// A person walking back and forth along a stretch of the route.
#[derive(Debug, Clone, Copy)]
pub struct Walker {
    /// Start of the stretch (route arclength).
    pub s0: f64,
    /// Length of the stretch.
    pub len: f64,
    /// Walking speed (m/s).
    pub speed: f64,
    /// Lateral offset from the centre line (m, left positive).
    pub offset: f64,
    /// Phase (s).
    pub phase: f64,
    /// Clothes variant.
    pub look: u8,
}

/// Sensor mounting: heights above the ground and forward offsets (m).
#[derive(Debug, Clone, Copy)]
pub struct Rig {
    /// LiDAR height.
    pub lidar_z: f64,
    /// LiDAR forward offset from base_link.
    pub lidar_x: f64,
    /// Camera height.
    pub camera_z: f64,
    /// Camera forward offset.
    pub camera_x: f64,
}

/// A world: static scene, route, driver, regions, people and rig.
#[derive(Debug, Clone)]
pub struct World {
    /// Which world.
    pub kind: WorldKind,
    /// Route name (`loop`, `training`, `unseen`).
    pub route_name: String,
    /// Static geometry.
    pub scene: Scene,
    /// The route driven.
    pub route: Route,
    /// Driver parameters.
    pub driver: DriverParams,
    /// Environment regions (campus).
    pub regions: Vec<Region>,
    /// People walking (corridor).
    pub walkers: Vec<Walker>,
    /// Lateral nudges around obstacles: (route arclength, wanted offset, half-width).
    pub nudges: Vec<(f64, f64, f64)>,
    /// Sensor mounting.
    pub rig: Rig,
    /// Region classes rasterised at 0.5 m, for per-pixel lookups.
    pub(crate) raster: RegionRaster,
}

/// Region indices on a grid (255 = none); exact polygon tests decide outside it.
#[derive(Debug, Clone, Default)]
pub(crate) struct RegionRaster {
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    cells: Vec<u8>,
    off_road: Option<usize>,
    parking: Option<usize>,
}

impl RegionRaster {
    fn build(regions: &[Region]) -> RegionRaster {
        if regions.is_empty() {
            return RegionRaster::default();
        }
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for r in regions {
            for p in &r.polygon {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        let cell = 0.5;
        let nx = ((hi[0] - lo[0]) / cell).ceil() as usize;
        let ny = ((hi[1] - lo[1]) / cell).ceil() as usize;
        let mut cells = vec![255u8; nx * ny];
        for y in 0..ny {
            for x in 0..nx {
                let p = [
                    lo[0] + (x as f64 + 0.5) * cell,
                    lo[1] + (y as f64 + 0.5) * cell,
                ];
                if let Some(i) = regions.iter().position(|r| r.contains(p)) {
                    cells[y * nx + x] = i as u8;
                }
            }
        }
        RegionRaster {
            origin: lo,
            cell,
            nx,
            ny,
            cells,
            off_road: regions.iter().position(|r| r.class == "off_road"),
            parking: regions.iter().position(|r| r.class == "parking_lot"),
        }
    }

    #[inline]
    fn get(&self, p: [f64; 2]) -> Option<usize> {
        if self.cells.is_empty() {
            return None;
        }
        let x = crate::sensors::camera::ffloor((p[0] - self.origin[0]) / self.cell);
        let y = crate::sensors::camera::ffloor((p[1] - self.origin[1]) / self.cell);
        if x < 0.0 || y < 0.0 || x as usize >= self.nx || y as usize >= self.ny {
            return None;
        }
        let c = self.cells[y as usize * self.nx + x as usize];
        (c != 255).then_some(c as usize)
    }
}

impl World {
    /// Builds a world; `route` picks the campus route (`training` or `unseen`).
    pub fn build(kind: WorldKind, route: &str, seed: u64) -> Result<World, String> {
        match kind {
            WorldKind::Corridor => Ok(corridor::build(seed)),
            WorldKind::Campus => campus::build(route, seed),
        }
    }

    /// People as cylinders at time `t` (s).
    pub fn people_at(&self, t: f64, out: &mut Vec<Cylinder>) {
        out.clear();
        for w in &self.walkers {
            // Ping-pong along the stretch.
            let period = 2.0 * w.len / w.speed;
            let ph = (t + w.phase).rem_euclid(period);
            let d = if ph * w.speed < w.len {
                ph * w.speed
            } else {
                2.0 * w.len - ph * w.speed
            };
            let (p, tan) = self.route.at(w.s0 + d);
            let n = [-tan[1], tan[0]];
            out.push(Cylinder {
                c: [p[0] + n[0] * w.offset, p[1] + n[1] * w.offset],
                r: 0.25,
                lo: 0.0,
                hi: 1.75,
                mat: Material::Person(w.look),
            });
        }
    }

    /// The class index (into `regions`) at a point, if any.
    pub fn region_at(&self, p: [f64; 2]) -> Option<usize> {
        self.regions.iter().position(|r| r.contains(p))
    }

    /// [`World::region_at`] from the 0.5 m raster (cheap; for textures, not labels).
    #[inline]
    pub fn region_fast(&self, p: [f64; 2]) -> Option<usize> {
        self.raster.get(p)
    }

    /// Index of the `off_road` region, if the world has one.
    #[inline]
    pub fn off_road_class(&self) -> Option<usize> {
        self.raster.off_road
    }

    /// Index of the `parking_lot` region, if the world has one.
    #[inline]
    pub fn parking_class(&self) -> Option<usize> {
        self.raster.parking
    }

    /// Whether a point is off-road, from the raster.
    #[inline]
    pub fn off_road_fast(&self, p: [f64; 2]) -> bool {
        self.raster.off_road.is_some() && self.region_fast(p) == self.raster.off_road
    }

    /// Completes a world built by a builder (rasterises the regions).
    pub(crate) fn finish(mut self) -> World {
        self.raster = RegionRaster::build(&self.regions);
        self
    }

    /// Visual-odometry noise factor at a point: 1 = feature-rich, larger = feature-poor.
    pub fn vo_noise_factor(&self, p: [f64; 2], yaw: f64) -> f64 {
        match self.kind {
            WorldKind::Corridor => {
                // Looking at a plain stretch: count plain walls among a few forward rays.
                let mut hits = Vec::new();
                let mut plain = 0;
                for k in -2..=2 {
                    let a = yaw + k as f64 * 0.25;
                    self.scene
                        .cast(p, [a.cos(), a.sin()], 30.0, &[], 1, |_| true, &mut hits);
                    if hits.first().is_some_and(|h| h.mat == Material::Plain) {
                        plain += 1;
                    }
                }
                1.0 + 0.8 * plain as f64
            }
            WorldKind::Campus => match self.region_at(p).map(|i| self.regions[i].class.as_str()) {
                Some("parking_lot") => 1.8,
                Some("off_road") => 1.4,
                _ => 1.0,
            },
        }
    }

    /// Whether the ground at a point is off-road (wheel slip).
    pub fn off_road(&self, p: [f64; 2]) -> bool {
        self.region_at(p)
            .is_some_and(|i| self.regions[i].class == "off_road")
    }
}

impl DriveEnv for World {
    fn speed_cap(&self, x: f64, y: f64, yaw: f64, t: f64) -> f64 {
        let mut cap = f64::INFINITY;
        if self.kind == WorldKind::Campus && self.off_road([x, y]) {
            cap = 2.5;
        }
        let mut people = Vec::new();
        self.people_at(t, &mut people);
        for c in &people {
            let dx = c.c[0] - x;
            let dy = c.c[1] - y;
            let ahead = dx * yaw.cos() + dy * yaw.sin();
            let side = -dx * yaw.sin() + dy * yaw.cos();
            if ahead > 0.0 && ahead < 4.0 && side.abs() < 0.9 {
                cap = cap.min(0.25 * ahead);
            }
        }
        cap
    }

    fn nudge(&self, s: f64, dir: f64) -> f64 {
        let mut off = 0.0;
        for &(s0, o, half) in &self.nudges {
            let d = (s - s0).rem_euclid(self.route.length);
            let d = d.min(self.route.length - d);
            if d < half {
                let f = 0.5 * (1.0 + (std::f64::consts::PI * d / half).cos());
                off += o * f * dir;
            }
        }
        off
    }

    fn terrain(&self, x: f64, y: f64, yaw: f64) -> (f64, f64, f64) {
        if self.kind != WorldKind::Campus {
            return (0.0, 0.0, 0.0);
        }
        let h = |x: f64, y: f64| campus::terrain_height(self, x, y);
        let e = 0.5;
        let z = h(x, y);
        let (c, s) = (yaw.cos(), yaw.sin());
        let fwd = (h(x + e * c, y + e * s) - h(x - e * c, y - e * s)) / (2.0 * e);
        let left = (h(x - e * s, y + e * c) - h(x + e * s, y - e * c)) / (2.0 * e);
        // Nose up on a rising slope is a negative pitch about y (REP 103: y left).
        (z, left.atan(), -fwd.atan())
    }
}

/// Appends the walls of the open polyline `pts` split into pieces of at most `piece` metres.
pub(crate) fn split_segment(a: [f64; 2], b: [f64; 2], piece: f64) -> Vec<([f64; 2], [f64; 2])> {
    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
    let n = (len / piece).ceil().max(1.0) as usize;
    (0..n)
        .map(|i| {
            let f0 = i as f64 / n as f64;
            let f1 = (i + 1) as f64 / n as f64;
            (
                [a[0] + f0 * (b[0] - a[0]), a[1] + f0 * (b[1] - a[1])],
                [a[0] + f1 * (b[0] - a[0]), a[1] + f1 * (b[1] - a[1])],
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_in_polygon() {
        let r = Region {
            class: "x".into(),
            polygon: vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]],
        };
        assert!(r.contains([5.0, 5.0]));
        assert!(!r.contains([15.0, 5.0]));
        assert!(!r.contains([-0.1, 5.0]));
    }
}
