//! The 2.5-D world both sensors see: vertical wall quads and vertical cylinders standing on a
//! flat ground plane (optionally under a flat ceiling), indexed by a uniform grid.
//!
//! Rays are cast horizontally; each hit keeps the object's height interval, so a LiDAR laser
//! or a camera pixel row decides by its elevation whether it hits the object, passes over it
//! or reaches the ground first. That keeps one 2-D traversal per camera column and per LiDAR
//! firing sequence instead of one per pixel or per laser.

/// What a surface is made of: its look in the camera and its reflectivity for the LiDAR.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// Painted corridor wall (variant picks the colour).
    Wall(u8),
    /// A featureless wall stretch: one flat colour, no seams (hard for visual odometry).
    Plain,
    /// A wall with posters and notice boards (feature-rich).
    Poster,
    /// A closed door (wood, with a frame).
    Door,
    /// A low trash can.
    TrashCan,
    /// A walking person (variant picks the clothes).
    Person(u8),
    /// Brick or concrete building facade with windows.
    Building(u8),
    /// Corrugated-metal shed.
    Shed,
    /// A parked car (variant picks the colour).
    Car(u8),
    /// A tree trunk and crown.
    Tree,
    /// A bush.
    Bush,
    /// A lamp post.
    Pole,
}

impl Material {
    /// LiDAR reflectivity (0–255) of the material.
    pub fn reflectivity(self) -> u8 {
        match self {
            Material::Wall(_) | Material::Plain => 60,
            Material::Poster => 90,
            Material::Door => 40,
            Material::TrashCan => 25,
            Material::Person(_) => 30,
            Material::Building(_) => 50,
            Material::Shed => 120,
            Material::Car(_) => 80,
            Material::Tree => 20,
            Material::Bush => 15,
            Material::Pole => 100,
        }
    }
}

/// A vertical quad over the segment `a`–`b`, from height `lo` to `hi` (m).
#[derive(Debug, Clone, Copy)]
pub struct Wall {
    /// Start of the segment (x, y).
    pub a: [f64; 2],
    /// End of the segment.
    pub b: [f64; 2],
    /// Bottom height.
    pub lo: f64,
    /// Top height.
    pub hi: f64,
    /// Surface material.
    pub mat: Material,
}

/// A vertical cylinder (trash can, person, tree, pole).
#[derive(Debug, Clone, Copy)]
pub struct Cylinder {
    /// Centre (x, y).
    pub c: [f64; 2],
    /// Radius.
    pub r: f64,
    /// Bottom height.
    pub lo: f64,
    /// Top height.
    pub hi: f64,
    /// Surface material.
    pub mat: Material,
}

/// One intersection of a horizontal ray with an object.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    /// Horizontal distance along the ray (m).
    pub t: f64,
    /// Object's bottom height.
    pub lo: f64,
    /// Object's top height.
    pub hi: f64,
    /// Surface material.
    pub mat: Material,
    /// Texture coordinate along the surface (m).
    pub u: f64,
    /// |cos| of the incidence angle (for shading).
    pub shade: f64,
}

/// The static scene with its grid, plus the environment around it.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Static walls.
    pub walls: Vec<Wall>,
    /// Static cylinders.
    pub cylinders: Vec<Cylinder>,
    /// Ceiling height (indoor), if any.
    pub ceiling: Option<f64>,
    origin: [f64; 2],
    cell: f64,
    nx: usize,
    ny: usize,
    // Object ids per cell: walls as their index, cylinders with the top bit set.
    cells: Vec<Vec<u32>>,
}

const CYL: u32 = 1 << 31;

#[inline(always)]
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

/// Intersection of the ray `o + t·d` (|d| = 1) with a wall, if in front.
#[inline]
pub fn hit_wall(w: &Wall, o: [f64; 2], d: [f64; 2]) -> Option<Hit> {
    let e = [w.b[0] - w.a[0], w.b[1] - w.a[1]];
    let denom = cross(d, e);
    if denom.abs() < 1e-12 {
        return None;
    }
    let ao = [w.a[0] - o[0], w.a[1] - o[1]];
    let t = cross(ao, e) / denom;
    let s = cross(ao, d) / denom;
    if t <= 1e-6 || !(0.0..=1.0).contains(&s) {
        return None;
    }
    let len = (e[0] * e[0] + e[1] * e[1]).sqrt();
    Some(Hit {
        t,
        lo: w.lo,
        hi: w.hi,
        mat: w.mat,
        u: s * len,
        shade: (denom / len).abs(),
    })
}

/// Intersection of the ray with a cylinder's side, if in front and the origin is outside.
#[inline]
pub fn hit_cylinder(c: &Cylinder, o: [f64; 2], d: [f64; 2]) -> Option<Hit> {
    let oc = [o[0] - c.c[0], o[1] - c.c[1]];
    let b = oc[0] * d[0] + oc[1] * d[1];
    let cc = oc[0] * oc[0] + oc[1] * oc[1] - c.r * c.r;
    if cc <= 0.0 {
        return None;
    }
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    if t <= 1e-6 {
        return None;
    }
    let p = [oc[0] + t * d[0], oc[1] + t * d[1]];
    let ang = p[1].atan2(p[0]);
    Some(Hit {
        t,
        lo: c.lo,
        hi: c.hi,
        mat: c.mat,
        u: ang * c.r,
        shade: (-(p[0] * d[0] + p[1] * d[1]) / c.r).clamp(0.0, 1.0),
    })
}

impl Scene {
    /// Builds the grid over all objects (cells of `cell` metres).
    pub fn new(
        walls: Vec<Wall>,
        cylinders: Vec<Cylinder>,
        ceiling: Option<f64>,
        cell: f64,
    ) -> Scene {
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        let mut grow = |p: [f64; 2], r: f64| {
            for k in 0..2 {
                min[k] = min[k].min(p[k] - r);
                max[k] = max[k].max(p[k] + r);
            }
        };
        for w in &walls {
            grow(w.a, 0.0);
            grow(w.b, 0.0);
        }
        for c in &cylinders {
            grow(c.c, c.r);
        }
        if !min[0].is_finite() {
            min = [0.0, 0.0];
            max = [1.0, 1.0];
        }
        let origin = [min[0] - cell, min[1] - cell];
        let nx = ((max[0] - origin[0]) / cell).ceil() as usize + 2;
        let ny = ((max[1] - origin[1]) / cell).ceil() as usize + 2;
        let mut s = Scene {
            walls,
            cylinders,
            ceiling,
            origin,
            cell,
            nx,
            ny,
            cells: vec![Vec::new(); nx * ny],
        };
        for i in 0..s.walls.len() {
            let w = s.walls[i];
            s.insert_box(
                [w.a[0].min(w.b[0]), w.a[1].min(w.b[1])],
                [w.a[0].max(w.b[0]), w.a[1].max(w.b[1])],
                i as u32,
            );
        }
        for i in 0..s.cylinders.len() {
            let c = s.cylinders[i];
            s.insert_box(
                [c.c[0] - c.r, c.c[1] - c.r],
                [c.c[0] + c.r, c.c[1] + c.r],
                i as u32 | CYL,
            );
        }
        s
    }

    fn cell_of(&self, p: [f64; 2]) -> (i64, i64) {
        (
            ((p[0] - self.origin[0]) / self.cell).floor() as i64,
            ((p[1] - self.origin[1]) / self.cell).floor() as i64,
        )
    }

    fn insert_box(&mut self, lo: [f64; 2], hi: [f64; 2], id: u32) {
        // A small margin registers objects on a cell border in both cells.
        let m = 1e-6 * self.cell;
        let (x0, y0) = self.cell_of([lo[0] - m, lo[1] - m]);
        let (x1, y1) = self.cell_of([hi[0] + m, hi[1] + m]);
        for y in y0.max(0)..=y1.min(self.ny as i64 - 1) {
            for x in x0.max(0)..=x1.min(self.nx as i64 - 1) {
                self.cells[y as usize * self.nx + x as usize].push(id);
            }
        }
    }

    /// Casts a horizontal ray from `o` along unit `d` up to `max_t`, appending hits nearest
    /// first to `hits` (cleared first). Stops after a hit for which `blocks(hit)` is true or
    /// after `max_hits`. `dynamic` objects (people) are tested by brute force.
    #[allow(clippy::too_many_arguments)]
    pub fn cast(
        &self,
        o: [f64; 2],
        d: [f64; 2],
        max_t: f64,
        dynamic: &[Cylinder],
        max_hits: usize,
        blocks: impl Fn(&Hit) -> bool,
        hits: &mut Vec<Hit>,
    ) {
        hits.clear();
        let mut dyn_hits: [Option<Hit>; 16] = [None; 16];
        let mut ndyn = 0;
        for c in dynamic.iter().take(16) {
            if let Some(h) = hit_cylinder(c, o, d) {
                if h.t < max_t {
                    dyn_hits[ndyn] = Some(h);
                    ndyn += 1;
                }
            }
        }
        dyn_hits[..ndyn].sort_by(|a, b| a.unwrap().t.total_cmp(&b.unwrap().t));
        let mut next_dyn = 0;

        // Amanatides–Woo traversal; an origin outside the grid steps through empty cells.
        let (mut ix, mut iy) = self.cell_of(o);
        let step_x: i64 = if d[0] >= 0.0 { 1 } else { -1 };
        let step_y: i64 = if d[1] >= 0.0 { 1 } else { -1 };
        let next_bound = |i: i64, step: i64, axis: usize| {
            self.origin[axis] + (i + if step > 0 { 1 } else { 0 }) as f64 * self.cell
        };
        let mut t_max_x = if d[0].abs() < 1e-15 {
            f64::INFINITY
        } else {
            (next_bound(ix, step_x, 0) - o[0]) / d[0]
        };
        let mut t_max_y = if d[1].abs() < 1e-15 {
            f64::INFINITY
        } else {
            (next_bound(iy, step_y, 1) - o[1]) / d[1]
        };
        let dt_x = if d[0].abs() < 1e-15 {
            f64::INFINITY
        } else {
            self.cell / d[0].abs()
        };
        let dt_y = if d[1].abs() < 1e-15 {
            f64::INFINITY
        } else {
            self.cell / d[1].abs()
        };
        let mut t_enter = 0.0f64;
        let mut buf: Vec<Hit> = Vec::with_capacity(8);
        // Ids accepted in the previous cell: a hit on a cell border is seen from both sides
        // (within the tolerance) and must count once.
        let mut prev_ids: Vec<u32> = Vec::with_capacity(8);
        let mut cur_ids: Vec<u32> = Vec::with_capacity(8);
        const EPS: f64 = 1e-9;
        loop {
            let t_exit = t_max_x.min(t_max_y).min(max_t);
            buf.clear();
            cur_ids.clear();
            if ix >= 0 && iy >= 0 && (ix as usize) < self.nx && (iy as usize) < self.ny {
                for &id in &self.cells[iy as usize * self.nx + ix as usize] {
                    let h = if id & CYL != 0 {
                        hit_cylinder(&self.cylinders[(id & !CYL) as usize], o, d)
                    } else {
                        hit_wall(&self.walls[id as usize], o, d)
                    };
                    if let Some(h) = h {
                        if h.t >= t_enter - EPS
                            && h.t < t_exit + EPS
                            && h.t < max_t
                            && !prev_ids.contains(&id)
                        {
                            buf.push(h);
                            cur_ids.push(id);
                        }
                    }
                }
            } else if (ix < 0 && step_x < 0)
                || (ix >= self.nx as i64 && step_x > 0)
                || (iy < 0 && step_y < 0)
                || (iy >= self.ny as i64 && step_y > 0)
            {
                // Outside the grid and moving away from it: only dynamic objects remain.
                break;
            }
            // Dynamic hits inside this cell's span merge in order.
            while next_dyn < ndyn && dyn_hits[next_dyn].unwrap().t < t_exit {
                buf.push(dyn_hits[next_dyn].unwrap());
                next_dyn += 1;
            }
            buf.sort_by(|a, b| a.t.total_cmp(&b.t));
            for h in &buf {
                hits.push(*h);
                if blocks(h) || hits.len() >= max_hits {
                    return;
                }
            }
            if t_exit >= max_t {
                return;
            }
            std::mem::swap(&mut prev_ids, &mut cur_ids);
            t_enter = t_exit;
            if t_max_x < t_max_y {
                ix += step_x;
                t_max_x += dt_x;
            } else {
                iy += step_y;
                t_max_y += dt_y;
            }
        }
        while next_dyn < ndyn {
            let h = dyn_hits[next_dyn].unwrap();
            hits.push(h);
            next_dyn += 1;
            if blocks(&h) || hits.len() >= max_hits {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_room() -> Scene {
        let w = |a: [f64; 2], b: [f64; 2]| Wall {
            a,
            b,
            lo: 0.0,
            hi: 2.5,
            mat: Material::Wall(0),
        };
        Scene::new(
            vec![
                w([-5.0, -5.0], [5.0, -5.0]),
                w([5.0, -5.0], [5.0, 5.0]),
                w([5.0, 5.0], [-5.0, 5.0]),
                w([-5.0, 5.0], [-5.0, -5.0]),
            ],
            vec![Cylinder {
                c: [2.0, 0.0],
                r: 0.25,
                lo: 0.0,
                hi: 0.7,
                mat: Material::TrashCan,
            }],
            Some(2.5),
            2.0,
        )
    }

    #[test]
    fn ray_sees_the_low_can_then_the_wall() {
        let s = box_room();
        let mut hits = Vec::new();
        s.cast(
            [0.0, 0.0],
            [1.0, 0.0],
            100.0,
            &[],
            8,
            |h| h.hi >= 2.5,
            &mut hits,
        );
        assert_eq!(hits.len(), 2);
        assert!((hits[0].t - 1.75).abs() < 1e-12);
        assert!((hits[1].t - 5.0).abs() < 1e-12);
        assert_eq!(hits[1].mat, Material::Wall(0));
    }

    #[test]
    fn grid_traversal_equals_brute_force_on_random_rays() {
        let s = box_room();
        let mut hits = Vec::new();
        for k in 0..720 {
            let a = (k as f64 * 0.5f64).to_radians();
            let d = [a.cos(), a.sin()];
            let o = [0.3, -1.1];
            s.cast(o, d, 100.0, &[], 8, |h| h.hi >= 2.5, &mut hits);
            let mut brute: Vec<Hit> = s.walls.iter().filter_map(|w| hit_wall(w, o, d)).collect();
            brute.extend(s.cylinders.iter().filter_map(|c| hit_cylinder(c, o, d)));
            brute.sort_by(|a, b| a.t.total_cmp(&b.t));
            let wall_t = brute.iter().find(|h| h.hi >= 2.5).unwrap().t;
            let expect: Vec<f64> = brute
                .iter()
                .map(|h| h.t)
                .filter(|t| *t <= wall_t + 1e-12)
                .collect();
            let got: Vec<f64> = hits.iter().map(|h| h.t).collect();
            assert_eq!(got.len(), expect.len(), "ray {k}");
            for (g, e) in got.iter().zip(&expect) {
                assert!((g - e).abs() < 1e-9, "ray {k}: {g} vs {e}");
            }
        }
    }
}
