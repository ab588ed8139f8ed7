//! The exact linearisation of the sampled loop: the continuous plant linearised by central
//! differences, discretised with ZOH and the fractional input delay by the matrix
//! exponential, closed with the same discrete controllers as a trial; from it the process
//! sensitivity J0 = S·G (II.1) as Markov parameters, and the loop's spectral radius.

use nalgebra::{DMatrix, SMatrix, Vector3};

use crate::control::AxisController;
use crate::error::{invalid_arg, PlantError, Result, AXES};
use crate::model::{Coulomb, Model};
use crate::sim::{Ring, WireBonder};

impl WireBonder {
    /// Continuous-time linearisation (A, B) of the plant at rest at output position `pos`,
    /// by central differences of the vector field (relative accuracy about 1e-9), with
    /// Coulomb friction as `coulomb` says.
    pub fn linearize(
        &self,
        pos: &Vector3<f64>,
        coulomb: Coulomb,
    ) -> (SMatrix<f64, 12, 12>, SMatrix<f64, 12, 3>) {
        let sliding;
        let m = if coulomb == Coulomb::Sliding && self.model.coulomb {
            sliding = Model {
                coulomb: false,
                ..self.model.clone()
            };
            &sliding
        } else {
            &self.model
        };
        let s0 = m.rest_state(pos);
        let u0 = m.hold_input(&s0);
        let mut a = SMatrix::<f64, 12, 12>::zeros();
        let mut b = SMatrix::<f64, 12, 3>::zeros();
        for j in 0..12 {
            let h = 1e-7 * (1.0 + s0[j].abs());
            let mut sp = s0;
            let mut sm = s0;
            sp[j] += h;
            sm[j] -= h;
            let col = (m.rhs(&sp, &u0) - m.rhs(&sm, &u0)) / (2.0 * h);
            a.set_column(j, &col);
        }
        for j in 0..3 {
            let h = 1e-6 * (1.0 + u0[j].abs());
            let mut up = u0;
            let mut um = u0;
            up[j] += h;
            um[j] -= h;
            let col = (m.rhs(&s0, &up) - m.rhs(&s0, &um)) / (2.0 * h);
            b.set_column(j, &col);
        }
        if !m.flexible {
            // The mode states are absent (always zero): give them a stable, undriven dynamics
            // so that they do not show up as eigenvalues on the unit circle.
            for i in 0..3 {
                let w = m.wm[i];
                a[(6 + i, 9 + i)] = 1.0;
                a[(9 + i, 6 + i)] = -w * w;
                a[(9 + i, 9 + i)] = -2.0 * m.zeta_m.max(0.1) * w;
            }
        }
        (a, b)
    }

    /// The linearised sampled loop at `pos`: ZOH with the (fractional) delay, exact by the
    /// matrix exponential.
    fn linear_loop(&self, pos: &Vector3<f64>, coulomb: Coulomb) -> LinearLoop {
        let (a, b) = self.linearize(pos, coulomb);
        let disc = |h: f64| -> (SMatrix<f64, 12, 12>, SMatrix<f64, 12, 3>) {
            let mut mm = SMatrix::<f64, 15, 15>::zeros();
            mm.fixed_view_mut::<12, 12>(0, 0).copy_from(&(a * h));
            mm.fixed_view_mut::<12, 3>(0, 12).copy_from(&(b * h));
            let e = mm.exp();
            (
                e.fixed_view::<12, 12>(0, 0).into_owned(),
                e.fixed_view::<12, 3>(0, 12).into_owned(),
            )
        };
        let d = self.delay_frac;
        let (phi, _) = disc(self.ts);
        let (phi_b, g0) = disc((1.0 - d) * self.ts);
        let g1 = if d > 0.0 {
            phi_b * disc(d * self.ts).1
        } else {
            SMatrix::<f64, 12, 3>::zeros()
        };
        let mut c = SMatrix::<f64, 3, 12>::zeros();
        c[(0, 0)] = 1.0;
        c[(1, 1)] = 1.0;
        c[(2, 2)] = -self.model.l;
        for i in 0..3 {
            c[(i, 6 + i)] = 1.0;
        }
        let mut ctrl = self.controllers.clone();
        ctrl.iter_mut().for_each(|c| c.reset());
        LinearLoop {
            phi,
            g0,
            g1,
            c,
            ctrl,
            x: SMatrix::<f64, 12, 1>::zeros(),
            ring: Ring::new(self.delay_int + 2, Vector3::zeros()),
            d_int: self.delay_int,
        }
    }

    /// Markov parameters of the process sensitivity J0 = S·G from f to y (II.1), linearised at
    /// rest at `pos` with Coulomb friction as `coulomb` says: flat row-major (3, 3, n),
    /// `h[(i*3 + j)*n + k]` = response of output i at sample k to a unit f_j at sample 0
    /// (h(0) = 0: no direct feedthrough).
    pub fn process_sensitivity(
        &self,
        n: usize,
        pos: &Vector3<f64>,
        coulomb: Coulomb,
    ) -> Result<Vec<f64>> {
        if n == 0 {
            return Err(invalid_arg("n", "must be >= 1"));
        }
        let mut out = milc_core::budget::zeros("process_sensitivity", &[3, 3, n])?;
        self.check_stable(pos, coulomb)?;
        for j in 0..3 {
            let mut lin = self.linear_loop(pos, coulomb);
            for k in 0..n {
                let mut f = Vector3::zeros();
                if k == 0 {
                    f[j] = 1.0;
                }
                let y = lin.step(&f);
                for i in 0..3 {
                    out[(i * 3 + j) * n + k] = y[i];
                }
            }
        }
        Ok(out)
    }

    /// The spectral radius of the linearised sampled loop at `pos`, Coulomb friction as
    /// `coulomb` says.
    ///
    /// Errors: a non-finite position, or a linearisation that is not finite there (the
    /// message names the cause).
    pub fn spectral_radius(&self, pos: &Vector3<f64>, coulomb: Coulomb) -> Result<f64> {
        if pos.iter().any(|v| !v.is_finite()) {
            return Err(invalid_arg("position", "must be finite"));
        }
        let radius = self.spectral_radius_unchecked(pos, coulomb);
        if radius.is_finite() {
            return Ok(radius);
        }
        Err(invalid_arg(
            "position",
            format!(
                "the loop linearised at [{:?}, {:?}, {:?}] is not finite (spectral radius {radius}): \
                 the position is outside the range the model's stiffness and geometry allow",
                pos[0], pos[1], pos[2]
            ),
        ))
    }

    fn spectral_radius_unchecked(&self, pos: &Vector3<f64>, coulomb: Coulomb) -> f64 {
        crate::lti::spectral_radius(&self.linear_loop(pos, coulomb).matrix())
    }

    pub(crate) fn check_stable(&self, pos: &Vector3<f64>, coulomb: Coulomb) -> Result<()> {
        let radius = self.spectral_radius(pos, coulomb)?;
        if radius < 1.0 - 1e-9 {
            return Ok(());
        }
        // Which axis grows most: simulate the linear loop from a perturbed state.
        let mut lin = self.linear_loop(pos, coulomb);
        lin.x[0] = 1e-6;
        lin.x[1] = 1e-6;
        lin.x[2] = 1e-5;
        let mut y = Vector3::zeros();
        for _ in 0..4000 {
            y = lin.step(&Vector3::zeros());
            let nrm = y.amax();
            if nrm > 1e100 || !nrm.is_finite() {
                break;
            }
        }
        let axis = (0..3)
            .max_by(|&i, &j| {
                y[i].abs()
                    .partial_cmp(&y[j].abs())
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .unwrap_or(0);
        Err(PlantError::UnstableLoop {
            axis: AXES[axis],
            radius,
            position: [pos[0], pos[1], pos[2]],
        })
    }
}

/// The linearised sampled loop (deviation variables, r = 0).
#[derive(Debug, Clone)]
struct LinearLoop {
    phi: SMatrix<f64, 12, 12>,
    g0: SMatrix<f64, 12, 3>,
    g1: SMatrix<f64, 12, 3>,
    c: SMatrix<f64, 3, 12>,
    ctrl: [AxisController; 3],
    x: SMatrix<f64, 12, 1>,
    ring: Ring,
    d_int: usize,
}

impl LinearLoop {
    /// Same timing as [`WireBonder::run`]: measure, control, apply, advance.
    fn step(&mut self, f: &Vector3<f64>) -> Vector3<f64> {
        let y = self.c * self.x;
        let mut u = Vector3::zeros();
        for i in 0..3 {
            u[i] = self.ctrl[i].step(-y[i]) + f[i];
        }
        self.ring.push(u);
        self.x = self.phi * self.x
            + self.g0 * self.ring.get(self.d_int)
            + self.g1 * self.ring.get(self.d_int + 1);
        y
    }

    fn state_len(&self) -> usize {
        12 + 3 * (self.d_int + 1) + 18
    }

    fn get_state(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.state_len());
        v.extend_from_slice(self.x.as_slice());
        for age in 0..=self.d_int {
            v.extend_from_slice(self.ring.get(age).as_slice());
        }
        for c in &self.ctrl {
            for st in &c.state {
                v.extend_from_slice(st);
            }
        }
        v
    }

    fn set_state(&mut self, v: &[f64]) {
        self.x.copy_from_slice(&v[..12]);
        let mut o = 12;
        // ring.get(age) for age 0..=d_int; rebuild by pushing oldest first.
        for age in (0..=self.d_int).rev() {
            let idx = o + 3 * age;
            self.ring.push(Vector3::new(v[idx], v[idx + 1], v[idx + 2]));
        }
        o += 3 * (self.d_int + 1);
        for c in self.ctrl.iter_mut() {
            for st in c.state.iter_mut() {
                st[0] = v[o];
                st[1] = v[o + 1];
                o += 2;
            }
        }
    }

    /// The closed-loop state-transition matrix (f = 0), by probing the linear step.
    fn matrix(&mut self) -> DMatrix<f64> {
        let n = self.state_len();
        let mut a = DMatrix::zeros(n, n);
        let mut e = vec![0.0; n];
        for j in 0..n {
            e.iter_mut().for_each(|x| *x = 0.0);
            e[j] = 1.0;
            self.set_state(&e);
            self.step(&Vector3::zeros());
            let col = self.get_state();
            for i in 0..n {
                a[(i, j)] = col[i];
            }
        }
        a
    }
}
