//! One pressurised membrane: rest shape, the obstacle problem on a grid, contact statistics.
//!
//! Coordinates are the bubble's *footprint frame* (see `membrane_scene::gripper`): `x` along the
//! footprint's long semi-axis, `y` along the short one, `z` the outward normal. The deflection `w`
//! is positive towards the finger plate (inward) and negative for an outward bulge.
//!
//! The discrete energy on a square grid of spacing `h` is
//! `E(w) = T/2 sum_edges (w_i - w_j)^2 + k h^2/2 sum_i w_i^2 + c/2 (sum_i w_i h^2)^2`
//! with `c = p_abs / V0` (isothermal gas), subject to `w_i >= phi_i` where the tool lies above
//! node `i` and `w = 0` outside the footprint. It is solved by projected successive
//! over-relaxation (PSOR), warm-started from the previous solution; the contact pressure is the
//! gradient of `E` at the constrained nodes (the active-set multipliers).

use crate::config::MembraneParams;
use membrane_scene::BubbleGeometry;

/// The rest shape of a membrane: [`BubbleGeometry`]'s cap (a spherical cap along the long
/// axis, the same profile scaled on the short one), with its gradient for the solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestShape {
    geometry: BubbleGeometry,
}

impl RestShape {
    /// The rest shape of a bubble geometry.
    pub fn new(geometry: &BubbleGeometry) -> Self {
        Self {
            geometry: *geometry,
        }
    }

    /// The bubble geometry the shape comes from.
    pub fn geometry(&self) -> &BubbleGeometry {
        &self.geometry
    }

    /// The cap's radius of curvature along the long axis, metres.
    pub fn radius_m(&self) -> f64 {
        self.geometry.cap_radius_m()
    }

    /// Squared elliptical radius `(x/a)^2 + (y/b)^2`; the footprint is `< 1`.
    pub fn rho2(&self, x_m: f64, y_m: f64) -> f64 {
        self.geometry.rho2(x_m, y_m)
    }

    /// Height of the rest surface above the footprint plane at `(x, y)`; 0 outside.
    pub fn height_m(&self, x_m: f64, y_m: f64) -> f64 {
        self.geometry.rest_height_m(x_m, y_m)
    }

    /// Gradient `(dz/dx, dz/dy)` of the rest surface; zero outside the footprint.
    pub fn gradient(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        let rho2 = self.rho2(x_m, y_m);
        if rho2 >= 1.0 {
            return (0.0, 0.0);
        }
        let a = self.geometry.semi_axis_long_m;
        let b = self.geometry.semi_axis_short_m;
        let r = self.radius_m();
        let s = (r * r - rho2 * a * a).max(1e-12).sqrt();
        // z = sqrt(R^2 - a^2 rho^2) - const, d(rho^2)/dx = 2x/a^2, d(rho^2)/dy = 2y/b^2.
        let dz_drho2 = -a * a / (2.0 * s);
        (
            dz_drho2 * 2.0 * x_m / (a * a),
            dz_drho2 * 2.0 * y_m / (b * b),
        )
    }
}

/// The square grid a membrane is solved on, covering the footprint's bounding box.
#[derive(Debug, Clone)]
pub struct MembraneGrid {
    /// Number of nodes along x.
    pub nx: usize,
    /// Number of nodes along y.
    pub ny: usize,
    /// Node spacing, metres.
    pub spacing_m: f64,
    /// x of node column 0, metres.
    pub x0_m: f64,
    /// y of node row 0, metres.
    pub y0_m: f64,
    /// Rest height per node (0 outside the footprint), row-major `j * nx + i`.
    pub rest_height_m: Vec<f64>,
    /// Indices of the free (inside the footprint) nodes.
    pub interior: Vec<usize>,
    /// The rest shape.
    pub rest: RestShape,
}

impl MembraneGrid {
    /// A grid of spacing `spacing_m` over the footprint of `rest`; a ring of fixed nodes
    /// (w = 0) surrounds the footprint.
    pub fn new(rest: RestShape, spacing_m: f64) -> Self {
        let a = rest.geometry().semi_axis_long_m;
        let b = rest.geometry().semi_axis_short_m;
        let half_x = (a / spacing_m).ceil() as usize + 1;
        let half_y = (b / spacing_m).ceil() as usize + 1;
        let nx = 2 * half_x + 1;
        let ny = 2 * half_y + 1;
        let x0_m = -(half_x as f64) * spacing_m;
        let y0_m = -(half_y as f64) * spacing_m;
        let mut rest_height_m = vec![0.0; nx * ny];
        let mut interior = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let x = x0_m + i as f64 * spacing_m;
                let y = y0_m + j as f64 * spacing_m;
                if rest.rho2(x, y) < 1.0 {
                    let k = j * nx + i;
                    rest_height_m[k] = rest.height_m(x, y);
                    interior.push(k);
                }
            }
        }
        Self {
            nx,
            ny,
            spacing_m,
            x0_m,
            y0_m,
            rest_height_m,
            interior,
            rest,
        }
    }

    /// Footprint coordinates `(x, y)` of node `k`.
    pub fn node_xy(&self, k: usize) -> (f64, f64) {
        let i = k % self.nx;
        let j = k / self.nx;
        (
            self.x0_m + i as f64 * self.spacing_m,
            self.y0_m + j as f64 * self.spacing_m,
        )
    }

    /// Bilinear interpolation of a node field at footprint coordinates `(x, y)`; 0 off the grid.
    pub fn interpolate(&self, field: &[f64], x_m: f64, y_m: f64) -> f64 {
        let (k, wx, wy) = match self.cell(x_m, y_m) {
            Some(c) => c,
            None => return 0.0,
        };
        let nx = self.nx;
        (1.0 - wy) * ((1.0 - wx) * field[k] + wx * field[k + 1])
            + wy * ((1.0 - wx) * field[k + nx] + wx * field[k + nx + 1])
    }

    /// The cell containing `(x, y)`: index of its lower-left node and the bilinear weights.
    pub fn cell(&self, x_m: f64, y_m: f64) -> Option<(usize, f64, f64)> {
        let fx = (x_m - self.x0_m) / self.spacing_m;
        let fy = (y_m - self.y0_m) / self.spacing_m;
        if fx < 0.0 || fy < 0.0 {
            return None;
        }
        let i = fx.floor() as usize;
        let j = fy.floor() as usize;
        if i + 1 >= self.nx || j + 1 >= self.ny {
            return None;
        }
        Some((j * self.nx + i, fx - i as f64, fy - j as f64))
    }
}

/// What one membrane solve found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactStats {
    /// Total normal force between membrane and tool (the grip force of this bubble), N.
    pub grip_n: f64,
    /// Contact patch area (the active set), m^2.
    pub patch_area_m2: f64,
    /// Equivalent patch radius `sqrt(A_c / pi)`, metres.
    pub patch_radius_m: f64,
    /// Pressure-weighted patch centre in footprint coordinates `(x, y)`, metres.
    pub patch_centre_m: (f64, f64),
    /// Torsional friction radius: the pressure-weighted mean distance of the patch from its
    /// centre, metres (`2/3 r_c` for a uniformly loaded disc). Torsional capacity is
    /// `mu N` times this.
    pub torsion_radius_m: f64,
    /// Rise of the gas pressure over its rest value, Pa.
    pub gas_rise_pa: f64,
    /// Largest inward deflection, metres.
    pub max_inward_m: f64,
    /// Largest outward bulge (most negative deflection), metres.
    pub max_bulge_m: f64,
    /// Largest penetration of the tool into the membrane (`phi - w`), metres.
    pub max_penetration_m: f64,
    /// PSOR sweeps the solve took.
    pub sweeps: usize,
}

/// One membrane: its grid, parameters, the current deflection and the obstacle.
#[derive(Debug, Clone)]
pub struct Membrane {
    /// The grid.
    pub grid: MembraneGrid,
    params: MembraneParams,
    neighbours: Vec<[usize; 4]>,
    /// Current deflection per grid node, metres (inward positive).
    pub deflection_m: Vec<f64>,
    /// Obstacle per grid node: lowest admissible deflection where the tool is above the node,
    /// `NaN` where it is not.
    pub obstacle_m: Vec<f64>,
    /// Contact force per node (active-set multiplier), N.
    pub contact_force_n: Vec<f64>,
    stats: ContactStats,
}

impl Membrane {
    /// A membrane at rest.
    pub fn new(geometry: &BubbleGeometry, params: MembraneParams) -> Self {
        let rest = RestShape::new(geometry);
        let grid = MembraneGrid::new(rest, params.grid_spacing_m);
        let nx = grid.nx;
        let neighbours = grid
            .interior
            .iter()
            .map(|&k| [k - 1, k + 1, k - nx, k + nx])
            .collect();
        let n = grid.nx * grid.ny;
        Self {
            grid,
            params,
            neighbours,
            deflection_m: vec![0.0; n],
            obstacle_m: vec![f64::NAN; n],
            contact_force_n: vec![0.0; n],
            stats: ContactStats::default(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &MembraneParams {
        &self.params
    }

    /// The statistics of the last solve.
    pub fn stats(&self) -> ContactStats {
        self.stats
    }

    /// Returns the membrane to rest (no obstacle, zero deflection).
    pub fn reset(&mut self) {
        self.deflection_m.iter_mut().for_each(|w| *w = 0.0);
        self.obstacle_m.iter_mut().for_each(|p| *p = f64::NAN);
        self.contact_force_n.iter_mut().for_each(|f| *f = 0.0);
        self.stats = ContactStats::default();
    }

    /// Gas stiffness `c = p_abs / V0`, Pa/m^3 (0 without a gas volume).
    fn gas_stiffness(&self) -> f64 {
        let p = &self.params;
        if p.gas_volume_m3 > 0.0 {
            (p.atmospheric_pressure_pa + p.gauge_pressure_pa) / p.gas_volume_m3
        } else {
            0.0
        }
    }

    /// Solves the obstacle problem for the current [`Membrane::obstacle_m`], warm-started from
    /// the current deflection, and returns the contact statistics.
    pub fn solve(&mut self) -> ContactStats {
        let t = self.params.tension_n_per_m;
        let h = self.grid.spacing_m;
        let h2 = h * h;
        let kh2 = self.params.local_stiffness_n_per_m3 * h2;
        let c = self.gas_stiffness();
        let diag = 4.0 * t + kh2 + c * h2 * h2;
        let omega = self.params.sor_omega;
        let tol = self.params.tolerance_m;
        let w = &mut self.deflection_m;
        let phi = &self.obstacle_m;
        let rest_h = &self.grid.rest_height_m;
        // Project the warm start onto the constraints first.
        let mut volume = 0.0;
        for &k in &self.grid.interior {
            if phi[k].is_finite() && w[k] < phi[k] {
                w[k] = phi[k].min(rest_h[k]);
            }
            volume += w[k] * h2;
        }
        let mut sweeps = 0;
        while sweeps < self.params.max_sweeps {
            sweeps += 1;
            let mut max_delta: f64 = 0.0;
            for (n, &k) in self.grid.interior.iter().enumerate() {
                let nb = &self.neighbours[n];
                let wk = w[k];
                let sum = w[nb[0]] + w[nb[1]] + w[nb[2]] + w[nb[3]];
                let g = t * (4.0 * wk - sum) + kh2 * wk + c * h2 * volume;
                let mut new = wk - omega * g / diag;
                let p = phi[k];
                if p.is_finite() && new < p {
                    new = p;
                }
                // The plate: the membrane cannot be pushed in past its rest height.
                let plate = rest_h[k];
                if new > plate {
                    new = plate;
                }
                let d = new - wk;
                volume += d * h2;
                w[k] = new;
                max_delta = max_delta.max(d.abs());
            }
            if max_delta < tol {
                break;
            }
        }
        // Multipliers: the energy gradient at the constrained nodes.
        let mut stats = ContactStats {
            sweeps,
            gas_rise_pa: c * volume,
            ..ContactStats::default()
        };
        let (mut cx, mut cy) = (0.0, 0.0);
        for (n, &k) in self.grid.interior.iter().enumerate() {
            let nb = &self.neighbours[n];
            let wk = w[k];
            stats.max_inward_m = stats.max_inward_m.max(wk);
            stats.max_bulge_m = stats.max_bulge_m.min(wk);
            self.contact_force_n[k] = 0.0;
            let p = phi[k];
            if !p.is_finite() {
                continue;
            }
            stats.max_penetration_m = stats.max_penetration_m.max(p - wk);
            let sum = w[nb[0]] + w[nb[1]] + w[nb[2]] + w[nb[3]];
            let g = t * (4.0 * wk - sum) + kh2 * wk + c * h2 * volume;
            if wk - p < 10.0 * tol && g > 0.0 {
                self.contact_force_n[k] = g;
                stats.grip_n += g;
                stats.patch_area_m2 += h2;
                let (x, y) = self.grid.node_xy(k);
                cx += g * x;
                cy += g * y;
            }
        }
        if stats.grip_n > 0.0 {
            let c = (cx / stats.grip_n, cy / stats.grip_n);
            stats.patch_centre_m = c;
            let mut moment = 0.0;
            for &k in &self.grid.interior {
                let f = self.contact_force_n[k];
                if f > 0.0 {
                    let (x, y) = self.grid.node_xy(k);
                    moment += f * (x - c.0).hypot(y - c.1);
                }
            }
            stats.torsion_radius_m = moment / stats.grip_n;
        }
        stats.patch_radius_m = (stats.patch_area_m2 / std::f64::consts::PI).sqrt();
        self.stats = stats;
        stats
    }
}
