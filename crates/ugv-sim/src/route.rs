//! Closed routes (polylines with arclength) and the tele-operator driver model that follows
//! them: pure pursuit to a look-ahead point, a slowly weaving lateral offset, a first-order
//! human reaction lag on the command and a vehicle lag behind the command.

use crate::rng::Rng;

/// A closed polyline route.
#[derive(Debug, Clone)]
pub struct Route {
    pts: Vec<[f64; 2]>,
    cum: Vec<f64>,
    /// Total length (m).
    pub length: f64,
}

impl Route {
    /// A closed route through `pts` (the last point connects back to the first).
    pub fn new(pts: Vec<[f64; 2]>) -> Route {
        assert!(pts.len() >= 3, "a route needs at least three points");
        let mut cum = vec![0.0];
        for i in 0..pts.len() {
            let a = pts[i];
            let b = pts[(i + 1) % pts.len()];
            let l = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
            cum.push(cum[i] + l);
        }
        let length = *cum.last().unwrap();
        Route { pts, cum, length }
    }

    /// The route's vertices.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.pts
    }

    /// Point and unit tangent at arclength `s` (wrapped).
    pub fn at(&self, s: f64) -> ([f64; 2], [f64; 2]) {
        let s = s.rem_euclid(self.length);
        let i = self
            .cum
            .partition_point(|c| *c <= s)
            .saturating_sub(1)
            .min(self.pts.len() - 1);
        let a = self.pts[i];
        let b = self.pts[(i + 1) % self.pts.len()];
        let l = self.cum[i + 1] - self.cum[i];
        let f = if l > 0.0 { (s - self.cum[i]) / l } else { 0.0 };
        let tan = if l > 0.0 {
            [(b[0] - a[0]) / l, (b[1] - a[1]) / l]
        } else {
            [1.0, 0.0]
        };
        ([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], tan)
    }

    /// Arclength of the point on the route nearest to `p`, searched near `hint`.
    pub fn project(&self, p: [f64; 2], hint: f64, window: f64) -> f64 {
        let mut best = (f64::INFINITY, hint);
        let n = 80;
        for k in 0..=n {
            let s = hint - window + 2.0 * window * k as f64 / n as f64;
            let (q, _) = self.at(s);
            let d = (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            if d < best.0 {
                best = (d, s);
            }
        }
        best.1
    }

    /// Largest heading change per metre within `ahead` metres after `s` in direction `dir`.
    pub fn curvature_ahead(&self, s: f64, dir: f64, ahead: f64) -> f64 {
        let step = 0.5;
        let mut kmax: f64 = 0.0;
        let (_, mut t0) = self.at(s);
        let mut d = step;
        while d <= ahead {
            let (_, t1) = self.at(s + dir * d);
            let ang = (t0[0] * t1[1] - t0[1] * t1[0]).atan2(t0[0] * t1[0] + t0[1] * t1[1]);
            kmax = kmax.max(ang.abs() / step);
            t0 = t1;
            d += step;
        }
        kmax
    }
}

/// The true vehicle state at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct State {
    /// Time since the drive start (s).
    pub t: f64,
    /// Position in the map frame (m).
    pub x: f64,
    /// Position in the map frame (m).
    pub y: f64,
    /// Height of the base above the map origin (m).
    pub z: f64,
    /// Heading (rad, counter-clockwise from +x).
    pub yaw: f64,
    /// Roll (rad).
    pub roll: f64,
    /// Pitch (rad).
    pub pitch: f64,
    /// Forward speed (m/s).
    pub v: f64,
    /// Yaw rate (rad/s).
    pub w: f64,
    /// Tele-operation command: speed (m/s).
    pub cmd_v: f64,
    /// Tele-operation command: yaw rate (rad/s).
    pub cmd_w: f64,
}

/// Driver parameters for a world.
#[derive(Debug, Clone)]
pub struct DriverParams {
    /// Cruise speed (m/s).
    pub v_max: f64,
    /// Lateral acceleration limit in turns (m/s²).
    pub a_lat: f64,
    /// Longitudinal acceleration limit (m/s²).
    pub a_lon: f64,
    /// Yaw-rate command limit (rad/s).
    pub w_max: f64,
    /// Standard deviation of the weaving lateral offset (m).
    pub weave: f64,
    /// Reverse the direction after every lap (turning on the spot).
    pub alternate: bool,
}

/// What the world tells the driver at a position: speed cap, lateral nudge, terrain.
pub trait DriveEnv {
    /// Speed cap at `(x, y)` and time `t` (people ahead, rough ground).
    fn speed_cap(&self, x: f64, y: f64, yaw: f64, t: f64) -> f64;
    /// Extra lateral offset (m, left positive) wanted at route arclength `s`, direction `dir`.
    fn nudge(&self, s: f64, dir: f64) -> f64;
    /// Terrain height, roll and pitch at a pose.
    fn terrain(&self, x: f64, y: f64, yaw: f64) -> (f64, f64, f64);
}

/// Steps the vehicle along its route at a fixed rate.
pub struct Driver {
    route: Route,
    p: DriverParams,
    rng: Rng,
    state: State,
    s: f64,
    dir: f64,
    travelled: f64,
    weave: f64,
    turning: Option<f64>,
    w_des_lp: f64,
    /// Completed laps.
    pub laps: u32,
}

/// Simulation step of the driver model (s).
pub const STEP: f64 = 0.005;

impl Driver {
    /// Starts at the route's first point, heading along it.
    pub fn new(route: Route, p: DriverParams, seed: u64) -> Driver {
        let (p0, t0) = route.at(0.0);
        let state = State {
            x: p0[0],
            y: p0[1],
            yaw: t0[1].atan2(t0[0]),
            ..State::default()
        };
        Driver {
            route,
            p,
            rng: Rng::new(seed, "driver"),
            state,
            s: 0.0,
            dir: 1.0,
            travelled: 0.0,
            weave: 0.0,
            turning: None,
            w_des_lp: 0.0,
            laps: 0,
        }
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The route followed.
    pub fn route(&self) -> &Route {
        &self.route
    }

    /// Advances one [`STEP`].
    pub fn step(&mut self, env: &dyn DriveEnv) {
        let dt = STEP;
        let st = &mut self.state;
        // Lateral weave: Ornstein–Uhlenbeck with a 4 s time constant.
        let tau = 4.0;
        self.weave +=
            -self.weave / tau * dt + self.p.weave * (2.0 / tau * dt).sqrt() * self.rng.normal();

        let (w_des, v_des) = if let Some(target_yaw) = self.turning {
            let err = wrap(target_yaw - st.yaw);
            if err.abs() < 0.02 {
                self.turning = None;
                self.dir = -self.dir;
                (0.0, 0.0)
            } else {
                ((2.0 * err).clamp(-0.6, 0.6), 0.0)
            }
        } else {
            self.s = self.route.project([st.x, st.y], self.s, 2.0);
            let look = (1.2 * st.v).max(1.5);
            let (q, t) = self.route.at(self.s + self.dir * look);
            let n = [-t[1] * self.dir, t[0] * self.dir];
            let off = self.weave + env.nudge(self.s + self.dir * look, self.dir);
            let target = [q[0] + n[0] * off, q[1] + n[1] * off];
            let dx = target[0] - st.x;
            let dy = target[1] - st.y;
            let alpha = wrap(dy.atan2(dx) - st.yaw);
            let kappa = 2.0 * alpha.sin() / look;
            let k_ahead = self
                .route
                .curvature_ahead(self.s, self.dir, 4.0 + 2.0 * st.v);
            let v_turn = (self.p.a_lat / k_ahead.max(1e-3)).sqrt();
            let v_cap = env.speed_cap(st.x, st.y, st.yaw, st.t);
            let v_des = self.p.v_max.min(v_turn).min(v_cap);
            // A sharp heading error (after a U-turn) first turns on the spot.
            let v_des = if alpha.abs() > 1.0 { 0.0 } else { v_des };
            (
                (st.v.max(0.3) * kappa).clamp(-self.p.w_max, self.p.w_max),
                v_des,
            )
        };
        // Human reaction: the command follows the wanted yaw rate with a 0.25 s lag plus
        // small corrections; the vehicle follows the command with a 0.15 s lag.
        self.w_des_lp += (w_des - self.w_des_lp) * (dt / 0.25);
        let jitter = 0.02 * self.rng.normal();
        st.cmd_w = (self.w_des_lp + jitter).clamp(-self.p.w_max, self.p.w_max);
        let dv = (v_des - st.cmd_v).clamp(-self.p.a_lon * dt, self.p.a_lon * dt);
        st.cmd_v = (st.cmd_v + dv).max(0.0);
        st.w += (st.cmd_w - st.w) * (dt / 0.15);
        st.v += (st.cmd_v - st.v) * (dt / 0.15);
        let yaw_mid = st.yaw + 0.5 * st.w * dt;
        st.x += st.v * yaw_mid.cos() * dt;
        st.y += st.v * yaw_mid.sin() * dt;
        st.yaw = wrap(st.yaw + st.w * dt);
        let (z, roll, pitch) = env.terrain(st.x, st.y, st.yaw);
        st.z = z;
        st.roll = roll;
        st.pitch = pitch;
        st.t += dt;
        self.travelled += st.v * dt;
        if self.turning.is_none() && self.travelled >= self.route.length {
            self.travelled = 0.0;
            self.laps += 1;
            if self.p.alternate {
                self.turning = Some(wrap(st.yaw + std::f64::consts::PI));
            }
        }
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap(a: f64) -> f64 {
    let mut a = a.rem_euclid(std::f64::consts::TAU);
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    }
    a
}

/// Linear interpolation of two states (angles along the shortest arc).
pub fn lerp(a: &State, b: &State, t: f64) -> State {
    let f = if b.t > a.t {
        ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let l = |x: f64, y: f64| x + (y - x) * f;
    State {
        t,
        x: l(a.x, b.x),
        y: l(a.y, b.y),
        z: l(a.z, b.z),
        yaw: wrap(a.yaw + wrap(b.yaw - a.yaw) * f),
        roll: l(a.roll, b.roll),
        pitch: l(a.pitch, b.pitch),
        v: l(a.v, b.v),
        w: l(a.w, b.w),
        cmd_v: l(a.cmd_v, b.cmd_v),
        cmd_w: l(a.cmd_w, b.cmd_w),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Flat;
    impl DriveEnv for Flat {
        fn speed_cap(&self, _: f64, _: f64, _: f64, _: f64) -> f64 {
            f64::INFINITY
        }
        fn nudge(&self, _: f64, _: f64) -> f64 {
            0.0
        }
        fn terrain(&self, _: f64, _: f64, _: f64) -> (f64, f64, f64) {
            (0.0, 0.0, 0.0)
        }
    }

    #[test]
    fn driver_stays_near_a_square_route_and_completes_laps() {
        let route = Route::new(vec![[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]);
        let p = DriverParams {
            v_max: 1.5,
            a_lat: 0.8,
            a_lon: 0.8,
            w_max: 1.0,
            weave: 0.1,
            alternate: true,
        };
        let mut d = Driver::new(route.clone(), p, 3);
        let mut worst: f64 = 0.0;
        let mut max_w: f64 = 0.0;
        let mut s = 0.0;
        while d.state().t < 150.0 {
            d.step(&Flat);
            let st = d.state();
            s = route.project([st.x, st.y], s, 1.0);
            let (q, _) = route.at(s);
            worst = worst.max(((q[0] - st.x).powi(2) + (q[1] - st.y).powi(2)).sqrt());
            max_w = max_w.max(st.w.abs());
        }
        assert!(worst < 0.6, "left the route by {worst} m");
        assert!(d.laps >= 1, "laps {}", d.laps);
        assert!(max_w <= 1.0 + 1e-9);
    }

    #[test]
    fn route_geometry() {
        let r = Route::new(vec![[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]);
        assert_eq!(r.length, 40.0);
        let (p, t) = r.at(15.0);
        assert_eq!(p, [10.0, 5.0]);
        assert_eq!(t, [0.0, 1.0]);
        assert!((r.project([10.2, 5.0], 14.0, 3.0) - 15.0).abs() < 0.1);
    }
}
