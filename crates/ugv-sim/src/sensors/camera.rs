//! The camera: a pinhole (72° horizontal FOV) ray-cast column by column through the same
//! scene the LiDAR sees, with procedural textures (seams, tiles, bricks, windows, foliage),
//! distance shading, slow lighting changes and sensor noise, then JPEG-encoded.
//!
//! The camera is held level (roll and pitch of the vehicle are not applied), which keeps one
//! horizontal ray per column exact. Rendering runs at 1/`subsample` resolution and is
//! upscaled by pixel replication, the cost lever for drives of hours.

use crate::rng::{hash3, mix64};
use crate::scene::{Cylinder, Hit, Material};
use crate::world::{World, WorldKind};

/// Pinhole intrinsics and output size.
#[derive(Debug, Clone, Copy)]
pub struct CameraModel {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Horizontal field of view (deg).
    pub hfov_deg: f64,
    /// Render at 1/subsample resolution (1 or 2).
    pub subsample: u32,
    /// JPEG quality (1–100).
    pub quality: u8,
}

impl Default for CameraModel {
    fn default() -> Self {
        CameraModel {
            width: 640,
            height: 480,
            hfov_deg: 72.0,
            subsample: 2,
            quality: 80,
        }
    }
}

impl CameraModel {
    /// Focal length in pixels (square pixels).
    pub fn fx(&self) -> f64 {
        (self.width as f64 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan()
    }

    /// Principal point (px).
    pub fn principal(&self) -> (f64, f64) {
        (
            (self.width as f64 - 1.0) / 2.0,
            (self.height as f64 - 1.0) / 2.0,
        )
    }
}

/// Camera pose for one frame: position (x, y), height, heading; time for lighting.
#[derive(Debug, Clone, Copy)]
pub struct CameraPose {
    /// Position (m).
    pub x: f64,
    /// Position (m).
    pub y: f64,
    /// Height (m).
    pub z: f64,
    /// Heading (rad).
    pub yaw: f64,
    /// Drive time (s), for lighting.
    pub t: f64,
    /// Frame index, for noise.
    pub frame: u64,
}

type Rgb = [f32; 3];

/// Positive remainder without libm's exact `fmod` (a tenth of the cost; texture-grade).
trait Fm {
    fn fm(self, p: f64) -> f64;
}

impl Fm for f64 {
    #[inline(always)]
    fn fm(self, p: f64) -> f64 {
        // `1.0 / p` folds to a constant for the literal periods used here: no division.
        let q = self * (1.0 / p);
        (q - ffloor(q)) * p
    }
}

/// `floor` by truncation: inlined, where `f64::floor` is a libm call without SSE4.1.
#[inline(always)]
pub(crate) fn ffloor(x: f64) -> f64 {
    let t = x as i64 as f64;
    // Branch-free: texture coordinates are as often negative as not.
    t - f64::from(u8::from(t > x))
}

/// Texture-grade value noise in [0, 1): one multiply-xorshift round, a fraction of
/// [`mix64`]'s cost per pixel (statistical quality is not needed here).
#[inline(always)]
fn noise(seed: u64, a: i64, b: i64) -> f32 {
    let mut h = seed
        ^ (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

fn palette(v: u8) -> Rgb {
    const P: [Rgb; 6] = [
        [205.0, 198.0, 180.0],
        [170.0, 185.0, 200.0],
        [215.0, 210.0, 200.0],
        [190.0, 200.0, 170.0],
        [200.0, 180.0, 160.0],
        [160.0, 160.0, 170.0],
    ];
    P[v as usize % P.len()]
}

fn surface(h: &Hit, z: f64, seed: u64) -> Rgb {
    let u = h.u;
    match h.mat {
        Material::Wall(v) => {
            let mut c = palette(v);
            // Baseboard, a dado band and panel seams every 1.2 m.
            if z < 0.12 {
                c = [70.0, 60.0, 55.0];
            } else if (0.95..1.0).contains(&z) {
                c = [120.0, 110.0, 100.0];
            }
            if u.fm(1.2) < 0.02 {
                c = [c[0] * 0.6, c[1] * 0.6, c[2] * 0.6];
            }
            let n = noise(seed, (u * 40.0) as i64, (z * 40.0) as i64) * 14.0;
            [c[0] + n, c[1] + n, c[2] + n]
        }
        Material::Plain => [196.0, 196.0, 192.0],
        Material::Poster => {
            let cell = (ffloor(u / 0.7) as i64, ffloor((z - 0.8) / 0.6) as i64);
            if (0..2).contains(&cell.1) && (u.fm(0.7) > 0.08) && (z - 0.8).fm(0.6) > 0.06 {
                let h = mix64(seed ^ (cell.0 as u64) << 8 ^ cell.1 as u64);
                let f = noise(seed, (u * 30.0) as i64, (z * 30.0) as i64) * 60.0;
                [
                    (h & 0xff) as f32 * 0.8 + f,
                    ((h >> 8) & 0xff) as f32 * 0.8 + f,
                    ((h >> 16) & 0xff) as f32 * 0.8,
                ]
            } else {
                [200.0, 195.0, 185.0]
            }
        }
        Material::Door => {
            if z > 2.1 {
                [205.0, 198.0, 180.0]
            } else if !(0.06..=0.94).contains(&(u.fm(1.0))) || z > 2.04 {
                [90.0, 70.0, 50.0]
            } else {
                let g = ((u * 23.0 + z * 2.0).sin() * 10.0) as f32;
                [140.0 + g, 100.0 + g, 65.0 + g]
            }
        }
        Material::TrashCan => {
            let s = if u.fm(0.12) < 0.06 { 1.0 } else { 0.85 };
            [40.0 * s, 90.0 * s, 60.0 * s]
        }
        Material::Person(v) => {
            if z > 1.55 {
                [200.0, 160.0, 130.0]
            } else if z > 0.85 {
                let c = [
                    [180.0, 40.0, 40.0],
                    [40.0, 70.0, 160.0],
                    [230.0, 230.0, 230.0],
                    [60.0, 140.0, 60.0],
                ];
                c[v as usize % 4]
            } else {
                [50.0, 50.0, 70.0]
            }
        }
        Material::Building(v) => {
            let win = u.fm(3.0) > 1.0 && u.fm(3.0) < 2.4 && z.fm(3.5) > 1.2 && z.fm(3.5) < 2.6;
            if win {
                [60.0, 80.0, 100.0]
            } else {
                let base = if v % 2 == 0 {
                    [150.0, 80.0, 60.0]
                } else {
                    [170.0, 170.0, 165.0]
                };
                let brick = if (z * 8.0).fm(1.0) < 0.1 { 0.8 } else { 1.0 };
                let n = noise(seed, (u * 20.0) as i64, (z * 20.0) as i64) * 20.0;
                [
                    base[0] * brick + n,
                    base[1] * brick + n,
                    base[2] * brick + n,
                ]
            }
        }
        Material::Shed => {
            let r = 0.85 + 0.15 * ((u * 25.0).sin() as f32);
            [150.0 * r, 160.0 * r, 165.0 * r]
        }
        Material::Car(v) => {
            let c = [
                [200.0, 30.0, 30.0],
                [30.0, 30.0, 35.0],
                [220.0, 220.0, 225.0],
                [40.0, 60.0, 150.0],
                [140.0, 140.0, 145.0],
                [200.0, 170.0, 40.0],
            ];
            if z > h.hi - 0.45 {
                [40.0, 50.0, 60.0]
            } else if z < 0.35 {
                [20.0, 20.0, 20.0]
            } else {
                c[v as usize % 6]
            }
        }
        Material::Tree => {
            if z < 2.0 {
                [90.0, 65.0, 40.0]
            } else {
                let n = noise(seed, (u * 12.0) as i64, (z * 12.0) as i64) * 70.0;
                [40.0 + n * 0.3, 90.0 + n, 35.0 + n * 0.2]
            }
        }
        Material::Bush => {
            let n = noise(seed, (u * 15.0) as i64, (z * 15.0) as i64) * 60.0;
            [60.0 + n * 0.4, 110.0 + n, 40.0]
        }
        Material::Pole => [120.0, 120.0, 125.0],
    }
}

fn ground(world: &World, p: [f64; 2], seed: u64) -> Rgb {
    match world.kind {
        WorldKind::Corridor => {
            // 0.6 m tiles with grout and speckle.
            let (tx, ty) = (p[0] / 0.6, p[1] / 0.6);
            let grout = tx.fm(1.0) < 0.04 || ty.fm(1.0) < 0.04;
            if grout {
                [95.0, 95.0, 90.0]
            } else {
                let cell =
                    mix64(seed ^ ((ffloor(tx) as i64 as u64) << 20) ^ ffloor(ty) as i64 as u64);
                let base = 150.0 + (cell & 31) as f32;
                let n = noise(seed, (p[0] * 50.0) as i64, (p[1] * 50.0) as i64) * 18.0;
                [base + n, base + n - 4.0, base + n - 10.0]
            }
        }
        WorldKind::Campus => {
            let region = world.region_fast(p);
            if region.is_some() && region == world.off_road_class() {
                let n = noise(seed, (p[0] * 8.0) as i64, (p[1] * 8.0) as i64);
                let m = noise(seed ^ 1, (p[0] * 1.5) as i64, (p[1] * 1.5) as i64);
                if m < 0.3 {
                    [120.0 + 40.0 * n, 100.0 + 30.0 * n, 70.0]
                } else {
                    [60.0 + 30.0 * n, 110.0 + 50.0 * n, 45.0 + 20.0 * n]
                }
            } else {
                let n = noise(seed, (p[0] * 20.0) as i64, (p[1] * 20.0) as i64) * 25.0;
                // Parking bay lines in the lot.
                let line = region.is_some()
                    && region == world.parking_class()
                    && p[0].fm(2.8) < 0.12
                    && (p[1].abs() > 15.0 && p[1].abs() < 30.0);
                if line {
                    [225.0, 225.0, 215.0]
                } else {
                    [85.0 + n, 85.0 + n, 90.0 + n]
                }
            }
        }
    }
}

/// Renders one RGB8 frame into `rgb` (resized to width × height × 3).
pub fn render(
    world: &World,
    model: &CameraModel,
    pose: &CameraPose,
    people: &[Cylinder],
    seed: u64,
    rgb: &mut Vec<u8>,
) {
    let (w, h) = (model.width as usize, model.height as usize);
    let sub = model.subsample.max(1) as usize;
    let (rw, rh) = (w / sub, h / sub);
    rgb.clear();
    rgb.resize(w * h * 3, 0);
    let f = model.fx() / sub as f64;
    let (cx, cy) = ((rw as f64 - 1.0) / 2.0, (rh as f64 - 1.0) / 2.0);
    let tex_seed = hash3(seed, 11, 0, 0);
    let frame_seed = hash3(seed, 12, pose.frame, 0);
    let indoor = world.kind == WorldKind::Corridor;
    // Lighting: a slow global drift plus, indoors, brighter and darker stretches.
    let light = 0.9 + 0.1 * (pose.t / 37.0).sin() as f32;
    let mut hits: Vec<Hit> = Vec::with_capacity(8);
    let ceiling = world.scene.ceiling;
    let tan_top = cy / f;
    let max_t = if indoor { 60.0 } else { 150.0 };
    // Pass 1, per column: the ray and the row span of every object it meets.
    let z0 = pose.z;
    let mut cols: Vec<Column> = Vec::with_capacity(rw);
    for u in 0..rw {
        let theta = ((cx - u as f64) / f).atan();
        let ct = theta.cos();
        let a = pose.yaw + theta;
        let d = [a.cos(), a.sin()];
        world.scene.cast(
            [pose.x, pose.y],
            d,
            max_t,
            people,
            8,
            |h| h.lo <= 0.0 && h.hi >= z0 + h.t * tan_top * ct,
            &mut hits,
        );
        let mut col = Column {
            d,
            ct,
            inv_ct: 1.0 / ct,
            n: 0,
            hits: [None; 8],
            spans: [(0, -1); 8],
        };
        for (i, hit) in hits.iter().enumerate().take(8) {
            // Rows where this object's height interval is seen: z = z0 + t·slope, with
            // slope = (cy − v)/f · cos θ.
            let k = f / (hit.t * ct);
            let v_top = (cy - (hit.hi - z0) * k).ceil() as i32;
            let v_bot = ffloor(cy - (hit.lo - z0) * k) as i32;
            col.hits[i] = Some(*hit);
            col.spans[i] = (v_top, v_bot);
            col.n = i + 1;
        }
        cols.push(col);
    }
    let stretch = if indoor {
        0.85 + 0.15 * ((pose.x / 9.0).sin() * (pose.y / 7.0).cos()) as f32
    } else {
        1.0
    };
    // Pass 2, row by row (cache-friendly writes), each render row replicated `sub` times.
    let mut row = vec![0u8; rw * 3];
    for v in 0..rh {
        let vi = v as i32;
        let row_slope = (cy - v as f64) / f;
        // Ground and ceiling distance along the optical axis for this row; per column it
        // grows by 1/cos θ.
        let t_ground = if row_slope < 0.0 {
            z0 / -row_slope
        } else {
            0.0
        };
        let t_ceiling = match ceiling {
            Some(zc) if row_slope > 0.0 => (zc - z0) / row_slope,
            _ => 0.0,
        };
        for (u, col) in cols.iter().enumerate() {
            let slope = row_slope * col.ct;
            let d = col.d;
            let c: Rgb;
            let mut shade = 1.0f32;
            let mut dist = 0.0f64;
            if let Some(i) = col.spans[..col.n]
                .iter()
                .position(|&(a, b)| vi >= a && vi <= b)
            {
                let hit = col.hits[i].as_ref().expect("span has a hit");
                let z = z0 + hit.t * slope;
                c = surface(hit, z, tex_seed);
                shade = 0.55 + 0.45 * hit.shade as f32;
                dist = hit.t;
            } else if slope < 0.0 {
                let t = t_ground * col.inv_ct;
                let p = [pose.x + d[0] * t, pose.y + d[1] * t];
                c = ground(world, p, tex_seed);
                dist = t;
            } else if ceiling.is_some() && slope > 0.0 {
                let t = t_ceiling * col.inv_ct;
                let p = [pose.x + d[0] * t, pose.y + d[1] * t];
                // Ceiling panels with light fittings every 3 m.
                let lamp = p[0].fm(3.0) < 0.6 && p[1].fm(3.0) < 0.6;
                c = if lamp {
                    [250.0, 250.0, 240.0]
                } else if p[0].fm(0.6) < 0.03 || p[1].fm(0.6) < 0.03 {
                    [150.0, 150.0, 150.0]
                } else {
                    [215.0, 215.0, 210.0]
                };
                dist = t;
            } else {
                let e = (slope * 3.0).min(1.0) as f32;
                c = [150.0 - 60.0 * e, 185.0 - 40.0 * e, 235.0 - 10.0 * e];
                shade = 1.0;
            }
            let att = if indoor {
                stretch / (1.0 + 0.035 * dist as f32)
            } else {
                1.0 / (1.0 + 0.002 * dist as f32)
            };
            let g = light * att * shade;
            let n = (noise(frame_seed, u as i64, v as i64) - 0.5) * 3.0;
            row[u * 3] = (c[0] * g + n).clamp(0.0, 255.0) as u8;
            row[u * 3 + 1] = (c[1] * g + n).clamp(0.0, 255.0) as u8;
            row[u * 3 + 2] = (c[2] * g + n).clamp(0.0, 255.0) as u8;
        }
        let first = v * sub * w * 3;
        {
            let out = &mut rgb[first..first + w * 3];
            if sub == 1 {
                out.copy_from_slice(&row);
            } else {
                for (u, px) in row.chunks_exact(3).enumerate() {
                    for dx in 0..sub {
                        let o = (u * sub + dx) * 3;
                        out[o..o + 3].copy_from_slice(px);
                    }
                }
            }
        }
        for dy in 1..sub {
            rgb.copy_within(first..first + w * 3, first + dy * w * 3);
        }
    }
}

struct Column {
    d: [f64; 2],
    ct: f64,
    inv_ct: f64,
    n: usize,
    hits: [Option<Hit>; 8],
    spans: [(i32, i32); 8],
}

pub use super::jpeg::encode_jpeg;
