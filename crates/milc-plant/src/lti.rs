//! A generic discrete LTI closed loop from one's own models: a strictly proper plant G
//! `(A_G, B_G, C_G)` under a discrete controller C `(A_C, B_C, C_C, D_C)` (errors → commands),
//! the feedforward f and an optional force law w added at the plant input, white measurement
//! noise on the outputs; its process sensitivity J0 = (I + GC)⁻¹G (II.1) as Markov
//! parameters, and its spectral radius.
//!
//! Per sample k, with the states x_G, x_C (the loop's state z = [x_G, x_C]):
//!
//! ```text
//! y_k     = C_G x_G,k                     the output the controller sees
//! ỹ_k     = y_k + n_k                     the measured output (noise n given per sample)
//! e_k     = r_k − y_k
//! u_k     = C_C x_C,k + D_C e_k + f_k + w_k,   w_k = force(t_k, ỹ_k, v_k)
//! x_G,k+1 = A_G x_G,k + B_G u_k
//! x_C,k+1 = A_C x_C,k + B_C e_k
//! ```
//!
//! with v_k = (ỹ_k − ỹ_k−1)/Ts (0 at k = 0) and t_k = t0 + k·Ts. The measurement noise is
//! added to the outputs a trial returns and the force law sees; the controller acts on the
//! noise-free output. A trial starts in the loop's steady state at r(0) and f(0) + w(0):
//! z = A_cl z + B_r r(0) + B_f (f(0) + w(0)), with w(0) = force(t0, C_y z, 0) evaluated at the
//! steady state without the force.
//!
//! Matrices are dense (nalgebra) where they are factored (the steady state, the eigenvalues);
//! the per-sample products skip the zeros of the models (controllers are block-diagonal per
//! axis, plants often modal).

use milc_core::error::fmt_shape;
use nalgebra::{DMatrix, DVector, Dyn, LU};

use crate::error::{invalid_arg, PlantError, Result};
use crate::sim::check_rows;

/// A discrete-time state-space model `x' = A x + B u`, `y = C x + D u`.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
}

impl StateSpace {
    /// The model `(A, B, C, D)`; `what` names it in errors. A is (nx, nx), B (nx, nu),
    /// C (ny, nx), D (ny, nu), every entry finite.
    pub fn new(
        what: &str,
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
    ) -> Result<Self> {
        let (nx, nu, ny) = (a.nrows(), b.ncols(), c.nrows());
        let dims = |m: &DMatrix<f64>| fmt_shape(&[m.nrows(), m.ncols()]);
        if a.ncols() != nx || b.nrows() != nx || c.ncols() != nx || d.shape() != (ny, nu) {
            return Err(invalid_arg(
                what,
                format!(
                    "expected A (nx, nx), B (nx, nu), C (ny, nx) and D (ny, nu) of one nx, nu \
                     and ny, got A {}, B {}, C {}, D {}",
                    dims(&a),
                    dims(&b),
                    dims(&c),
                    dims(&d)
                ),
            ));
        }
        for (name, m) in [("A", &a), ("B", &b), ("C", &c), ("D", &d)] {
            if let Some(k) = m.iter().position(|v| !v.is_finite()) {
                // nalgebra stores column-major: entry k is (k % rows, k / rows)
                let (i, j) = (k % m.nrows(), k / m.nrows());
                return Err(invalid_arg(
                    what,
                    format!("{name} is not finite at ({i}, {j}) (value {})", m[(i, j)]),
                ));
            }
        }
        Ok(StateSpace { a, b, c, d })
    }

    /// Number of states.
    pub fn nx(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs.
    pub fn nu(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs.
    pub fn ny(&self) -> usize {
        self.c.nrows()
    }
    /// The matrices `(A, B, C, D)`.
    pub fn matrices(&self) -> [&DMatrix<f64>; 4] {
        [&self.a, &self.b, &self.c, &self.d]
    }

    /// Markov parameters h(0) = D, h(k) = C A^(k−1) B for k = 1..n−1: flat row-major
    /// (ny, nu, n), `h[(i*nu + j)*n + k]` the response of output i at sample k to a unit
    /// pulse on input j at sample 0 (the convention of (IV.1)).
    ///
    /// Errors: an array that does not fit in the memory budget.
    pub fn markov(&self, n: usize) -> Result<Vec<f64>> {
        let (nu, ny) = (self.nu(), self.ny());
        let mut h = milc_core::budget::zeros("markov", &[ny, nu, n])?;
        if n == 0 {
            return Ok(h);
        }
        for i in 0..ny {
            for j in 0..nu {
                h[(i * nu + j) * n] = self.d[(i, j)];
            }
        }
        if n == 1 || self.nx() == 0 {
            return Ok(h);
        }
        let (a, c) = (Sparse::new(&self.a), Sparse::new(&self.c));
        let mut x = vec![0.0; self.nx()];
        let mut next = vec![0.0; self.nx()];
        let mut y = vec![0.0; ny];
        for j in 0..nu {
            x.copy_from_slice(self.b.column(j).as_slice());
            for k in 1..n {
                c.mul_into(&x, &mut y);
                for (i, yi) in y.iter().enumerate() {
                    h[(i * nu + j) * n + k] = *yi;
                }
                if k + 1 < n {
                    a.mul_into(&x, &mut next);
                    std::mem::swap(&mut x, &mut next);
                }
            }
        }
        Ok(h)
    }
}

/// The nonzeros of a matrix row by row, for products that skip the zeros.
#[derive(Debug, Clone)]
struct Sparse {
    start: Vec<usize>,
    col: Vec<usize>,
    val: Vec<f64>,
}

impl Sparse {
    fn new(m: &DMatrix<f64>) -> Self {
        let mut s = Sparse {
            start: Vec::with_capacity(m.nrows() + 1),
            col: Vec::new(),
            val: Vec::new(),
        };
        s.start.push(0);
        for i in 0..m.nrows() {
            for j in 0..m.ncols() {
                let v = m[(i, j)];
                if v != 0.0 {
                    s.col.push(j);
                    s.val.push(v);
                }
            }
            s.start.push(s.col.len());
        }
        s
    }

    /// `out[i] += Σ_j M[i, j] x[j]`.
    #[inline]
    fn mul_add(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate() {
            let (lo, hi) = (self.start[i], self.start[i + 1]);
            let mut s = 0.0;
            for (c, v) in self.col[lo..hi].iter().zip(&self.val[lo..hi]) {
                s += v * x[*c];
            }
            *o += s;
        }
    }

    /// `out = M x`.
    #[inline]
    fn mul_into(&self, x: &[f64], out: &mut [f64]) {
        out.iter_mut().for_each(|o| *o = 0.0);
        self.mul_add(x, out);
    }
}

/// The largest eigenvalue modulus of a square matrix (0 for an empty one): by the real Schur
/// form, by power iteration should that not converge.
pub(crate) fn spectral_radius(a: &DMatrix<f64>) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    match nalgebra::linalg::Schur::try_new(a.clone(), 1e-14, 100_000) {
        Some(schur) => schur
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max),
        None => {
            let mut v = DVector::<f64>::from_element(a.nrows(), 1.0);
            let mut r = 0.0;
            for _ in 0..2000 {
                let w = a * &v;
                r = w.norm() / v.norm();
                v = w / r.max(1e-300);
            }
            r
        }
    }
}

/// The loop's matrices in z = [x_G, x_C]: z' = A_cl z + B_r r + B_f (f + w), y = C_y z.
#[derive(Debug, Clone)]
struct Assembled {
    acl: DMatrix<f64>,
    br: DMatrix<f64>,
    bf: DMatrix<f64>,
    cy: DMatrix<f64>,
}

/// Check that G and C close a loop (G strictly proper, C from G's outputs to its inputs, one
/// sample time) and assemble its matrices.
fn assemble(g: &StateSpace, c: &StateSpace, dt_g: f64, dt_c: f64) -> Result<Assembled> {
    if !(dt_g.is_finite() && dt_g > 0.0) {
        return Err(invalid_arg(
            "G",
            format!("expected a sample time > 0, got {dt_g}"),
        ));
    }
    if g.d.iter().any(|v| *v != 0.0) {
        return Err(invalid_arg(
            "G",
            "expected a strictly proper plant (D = 0): an output that depends on the input of \
             the same sample makes an algebraic loop",
        ));
    }
    let (ny, nu) = (g.ny(), g.nu());
    if c.nu() != ny || c.ny() != nu {
        return Err(invalid_arg(
            "C",
            format!(
                "expected a controller from {ny} errors to {nu} commands (G has {nu} inputs, \
                 {ny} outputs), got {} inputs and {} outputs",
                c.nu(),
                c.ny()
            ),
        ));
    }
    let gap = (dt_g - dt_c).abs();
    if gap.is_nan() || gap > 1e-12 * dt_g {
        return Err(invalid_arg(
            "C",
            format!("sample time {dt_c} differs from G's {dt_g}"),
        ));
    }
    let (ng, nc) = (g.nx(), c.nx());
    let nz = ng + nc;
    let bg_dc = &g.b * &c.d;
    let mut acl = DMatrix::zeros(nz, nz);
    acl.view_mut((0, 0), (ng, ng))
        .copy_from(&(&g.a - &bg_dc * &g.c));
    acl.view_mut((0, ng), (ng, nc)).copy_from(&(&g.b * &c.c));
    acl.view_mut((ng, 0), (nc, ng)).copy_from(&(-(&c.b * &g.c)));
    acl.view_mut((ng, ng), (nc, nc)).copy_from(&c.a);
    let mut br = DMatrix::zeros(nz, ny);
    br.view_mut((0, 0), (ng, ny)).copy_from(&bg_dc);
    br.view_mut((ng, 0), (nc, ny)).copy_from(&c.b);
    let mut bf = DMatrix::zeros(nz, nu);
    bf.view_mut((0, 0), (ng, nu)).copy_from(&g.b);
    let mut cy = DMatrix::zeros(ny, nz);
    cy.view_mut((0, 0), (ny, ng)).copy_from(&g.c);
    Ok(Assembled { acl, br, bf, cy })
}

/// The spectral radius of the loop G, C close (see [`ClosedLoop::new`] for the checks), stable
/// or not.
pub fn closed_loop_radius(g: &StateSpace, c: &StateSpace, dt_g: f64, dt_c: f64) -> Result<f64> {
    Ok(spectral_radius(&assemble(g, c, dt_g, dt_c)?.acl))
}

/// Outputs of one trial of a [`ClosedLoop`], flat row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopTrial {
    /// The measured outputs ỹ (n, ny), with the noise.
    pub y: Vec<f64>,
    /// The plant input u (n, nu): controller + feedforward + the force law's force.
    pub u: Vec<f64>,
}

/// The discrete closed loop of a strictly proper plant and a controller (see the module
/// documentation for the equations).
#[derive(Debug, Clone)]
pub struct ClosedLoop {
    ny: usize,
    nu: usize,
    ng: usize,
    fs: f64,
    ag: Sparse,
    bg: Sparse,
    cg: Sparse,
    ac: Sparse,
    bc: Sparse,
    cc: Sparse,
    dc: Sparse,
    /// The loop from f to y: (A_cl, B_f, C_y, 0).
    sensitivity: StateSpace,
    br: DMatrix<f64>,
    /// LU factors of I − A_cl, for the steady state.
    lu: LU<f64, Dyn, Dyn>,
    radius: f64,
}

/// What a force law `force(t, ỹ, v)` returns: the nu values added to the plant input at time
/// t from the measured outputs ỹ and their velocities v, or the law's own error.
pub type ForceResult<E> = std::result::Result<Vec<f64>, E>;

impl ClosedLoop {
    /// Close the loop of the plant `g` (sample time `dt_g`) and the controller `c` (`dt_c`).
    ///
    /// Errors ([`PlantError::InvalidArgument`] naming `G`, `C` or both): G not strictly
    /// proper, C not from G's ny outputs to its nu inputs, different sample times, an unstable
    /// loop (spectral radius ≥ 1).
    pub fn new(g: &StateSpace, c: &StateSpace, dt_g: f64, dt_c: f64) -> Result<Self> {
        let parts = assemble(g, c, dt_g, dt_c)?;
        let radius = spectral_radius(&parts.acl);
        if radius.is_nan() || radius >= 1.0 {
            return Err(invalid_arg(
                "G, C",
                format!("the closed loop is unstable (spectral radius {radius:.6})"),
            ));
        }
        let nz = parts.acl.nrows();
        let lu = (DMatrix::identity(nz, nz) - &parts.acl).lu();
        let (ny, nu) = (g.ny(), g.nu());
        Ok(ClosedLoop {
            ny,
            nu,
            ng: g.nx(),
            fs: 1.0 / dt_g,
            ag: Sparse::new(&g.a),
            bg: Sparse::new(&g.b),
            cg: Sparse::new(&g.c),
            ac: Sparse::new(&c.a),
            bc: Sparse::new(&c.b),
            cc: Sparse::new(&c.c),
            dc: Sparse::new(&c.d),
            sensitivity: StateSpace {
                a: parts.acl,
                b: parts.bf,
                c: parts.cy,
                d: DMatrix::zeros(ny, nu),
            },
            br: parts.br,
            lu,
            radius,
        })
    }

    /// Number of outputs.
    pub fn ny(&self) -> usize {
        self.ny
    }
    /// Number of inputs.
    pub fn nu(&self) -> usize {
        self.nu
    }
    /// Number of states (plant and controller).
    pub fn nx(&self) -> usize {
        self.sensitivity.nx()
    }
    /// Sample rate in Hz (1/Ts of the models).
    pub fn fs(&self) -> f64 {
        self.fs
    }
    /// The spectral radius of A_cl (< 1).
    pub fn spectral_radius(&self) -> f64 {
        self.radius
    }
    /// The state space of J0 = (I + GC)⁻¹G from the feedforward to the outputs:
    /// `(A_cl, B_f, C_y, 0)` in the states of the plant then the controller.
    pub fn sensitivity(&self) -> &StateSpace {
        &self.sensitivity
    }

    /// Markov parameters (ny, nu, n), flat row-major, of J0 = (I + GC)⁻¹G from the
    /// feedforward to the outputs (II.1) of the linear loop (without the force law).
    pub fn process_sensitivity(&self, n: usize) -> Result<Vec<f64>> {
        if n == 0 {
            return Err(invalid_arg("n", "must be >= 1"));
        }
        self.sensitivity.markov(n)
    }

    /// Check a force law's value at time `t`: `shape` (nu,), every value finite.
    pub fn check_force(&self, t: f64, shape: &[usize], w: &[f64]) -> Result<()> {
        if shape == [self.nu] && w.len() == self.nu && w.iter().all(|v| v.is_finite()) {
            return Ok(());
        }
        Err(invalid_arg(
            "force",
            format!(
                "expected {} finite values from force(t, y, v), got {w:?} of shape {} at t = \
                 {t} s",
                self.nu,
                fmt_shape(shape)
            ),
        ))
    }

    /// The steady state z = A_cl z + B_r r0 + B_f u0.
    fn steady_state(&self, r0: &[f64], u0: &[f64]) -> Result<DVector<f64>> {
        let rhs = &self.br * DVector::from_column_slice(r0)
            + &self.sensitivity.b * DVector::from_column_slice(u0);
        self.lu.solve(&rhs).ok_or_else(|| {
            invalid_arg("G, C", "I − A_cl is singular: the loop has no steady state")
        })
    }

    /// One trial without a force law: `r` (n, ny) the reference, `f` (n, nu) the feedforward,
    /// `noise` (n, ny) the measurement noise (None: none), `t0` the time of sample 0; all flat
    /// row-major.
    ///
    /// Errors: shapes or non-finite inputs (naming the argument, channel and sample), a loop
    /// whose signals leave the floating-point range ([`PlantError::LoopDiverged`] naming the
    /// sample).
    pub fn run(&self, r: &[f64], f: &[f64], noise: Option<&[f64]>, t0: f64) -> Result<LoopTrial> {
        type NoForce = fn(f64, &[f64], &[f64]) -> ForceResult<PlantError>;
        self.simulate(r, f, noise, t0, None::<NoForce>)
    }

    /// One trial with the force law `force(t, ỹ, v)` called at every sample (and once at the
    /// steady state); its errors are returned as they are, its values checked by
    /// [`ClosedLoop::check_force`]. Otherwise as [`ClosedLoop::run`].
    pub fn run_with_force<E, F>(
        &self,
        r: &[f64],
        f: &[f64],
        noise: Option<&[f64]>,
        t0: f64,
        force: F,
    ) -> std::result::Result<LoopTrial, E>
    where
        E: From<PlantError>,
        F: FnMut(f64, &[f64], &[f64]) -> ForceResult<E>,
    {
        self.simulate(r, f, noise, t0, Some(force))
    }

    fn simulate<E, F>(
        &self,
        r: &[f64],
        f: &[f64],
        noise: Option<&[f64]>,
        t0: f64,
        mut force: Option<F>,
    ) -> std::result::Result<LoopTrial, E>
    where
        E: From<PlantError>,
        F: FnMut(f64, &[f64], &[f64]) -> ForceResult<E>,
    {
        let (ny, nu, ng) = (self.ny, self.nu, self.ng);
        let n = r.len() / ny.max(1);
        if n == 0 {
            return Err(invalid_arg("reference", "needs at least one sample").into());
        }
        check_rows("reference", r, n, ny)?;
        check_rows("f", f, n, nu)?;
        if let Some(v) = noise {
            check_rows("noise", v, n, ny)?;
        }
        if !t0.is_finite() {
            return Err(invalid_arg("t0", format!("must be finite, got {t0}")).into());
        }
        let dt = 1.0 / self.fs;
        let mut w = vec![0.0; nu];
        let mut z = self.steady_state(&r[..ny], &f[..nu])?;
        if let Some(law) = force.as_mut() {
            let y0 = &self.sensitivity.c * &z;
            w = law(t0, y0.as_slice(), &vec![0.0; ny])?;
            self.check_force(t0, &[w.len()], &w)?;
            let u0: Vec<f64> = f[..nu].iter().zip(&w).map(|(a, b)| a + b).collect();
            z = self.steady_state(&r[..ny], &u0)?;
        }
        let (mut xg, mut xc) = (z.as_slice()[..ng].to_vec(), z.as_slice()[ng..].to_vec());
        let (mut xg_next, mut xc_next) = (vec![0.0; xg.len()], vec![0.0; xc.len()]);
        let mut out = LoopTrial {
            y: vec![0.0; n * ny],
            u: vec![0.0; n * nu],
        };
        let (mut y, mut e, mut u) = (vec![0.0; ny], vec![0.0; ny], vec![0.0; nu]);
        let mut v = vec![0.0; ny];
        for k in 0..n {
            let rk = &r[k * ny..(k + 1) * ny];
            self.cg.mul_into(&xg, &mut y);
            for i in 0..ny {
                e[i] = rk[i] - y[i];
            }
            let ym = &mut out.y[k * ny..(k + 1) * ny];
            ym.copy_from_slice(&y);
            if let Some(nk) = noise {
                for (o, x) in ym.iter_mut().zip(&nk[k * ny..(k + 1) * ny]) {
                    *o += x;
                }
            }
            if let Some(law) = force.as_mut() {
                if k > 0 {
                    let prev = &out.y[(k - 1) * ny..k * ny];
                    let now = &out.y[k * ny..(k + 1) * ny];
                    for i in 0..ny {
                        v[i] = (now[i] - prev[i]) / dt;
                    }
                }
                let t = t0 + k as f64 * dt;
                w = law(t, &out.y[k * ny..(k + 1) * ny], &v)?;
                self.check_force(t, &[w.len()], &w)?;
            }
            self.cc.mul_into(&xc, &mut u);
            self.dc.mul_add(&e, &mut u);
            for j in 0..nu {
                u[j] = u[j] + f[k * nu + j] + w[j];
            }
            let ym = &out.y[k * ny..(k + 1) * ny];
            let bad = ym
                .iter()
                .position(|x| !x.is_finite())
                .map(|i| format!("output {i}"))
                .or_else(|| {
                    u.iter()
                        .position(|x| !x.is_finite())
                        .map(|j| format!("input {j}"))
                });
            if let Some(signal) = bad {
                return Err(PlantError::LoopDiverged { sample: k, signal }.into());
            }
            out.u[k * nu..(k + 1) * nu].copy_from_slice(&u);
            self.ag.mul_into(&xg, &mut xg_next);
            self.bg.mul_add(&u, &mut xg_next);
            self.ac.mul_into(&xc, &mut xc_next);
            self.bc.mul_add(&e, &mut xc_next);
            std::mem::swap(&mut xg, &mut xg_next);
            std::mem::swap(&mut xc, &mut xc_next);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A double integrator 1/(m s²) sampled with ZOH at `ts`, and a discrete PD + lead
    /// controller (one state).
    fn siso(ts: f64) -> (StateSpace, StateSpace) {
        let m = 2.0;
        let g = StateSpace::new(
            "G",
            DMatrix::from_row_slice(2, 2, &[1.0, ts, 0.0, 1.0]),
            DMatrix::from_row_slice(2, 1, &[ts * ts / (2.0 * m), ts / m]),
            DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        // C(z) = k (1 − a z⁻¹)/(1 − b z⁻¹): x' = b x + e, u = k (b − a) x + k e
        let (k, a, b) = (4000.0, 0.98, 0.6);
        let c = StateSpace::new(
            "C",
            DMatrix::from_row_slice(1, 1, &[b]),
            DMatrix::from_row_slice(1, 1, &[1.0]),
            DMatrix::from_row_slice(1, 1, &[k * (b - a)]),
            DMatrix::from_row_slice(1, 1, &[k]),
        )
        .unwrap();
        (g, c)
    }

    #[test]
    fn markov_of_a_first_order_system() {
        let s = StateSpace::new(
            "sys",
            DMatrix::from_row_slice(1, 1, &[0.5]),
            DMatrix::from_row_slice(1, 1, &[1.0]),
            DMatrix::from_row_slice(1, 1, &[2.0]),
            DMatrix::from_row_slice(1, 1, &[3.0]),
        )
        .unwrap();
        assert_eq!(s.markov(5).unwrap(), vec![3.0, 2.0, 1.0, 0.5, 0.25]);
    }

    #[test]
    fn a_pulse_of_f_gives_the_process_sensitivity() {
        let ts = 1e-3;
        let (g, c) = siso(ts);
        let lp = ClosedLoop::new(&g, &c, ts, ts).unwrap();
        assert!(lp.spectral_radius() < 1.0);
        let n = 300;
        let r = vec![0.0; n];
        let mut f = vec![0.0; n];
        f[0] = 1.0;
        let trial = lp.run(&r, &f, None, 0.0).unwrap();
        // f(0) ≠ 0 starts the loop in the steady state of a constant f(0): compare from rest
        let base = lp.run(&r, &vec![0.0; n], None, 0.0).unwrap();
        assert!(base.y.iter().all(|v| *v == 0.0));
        let h = lp.process_sensitivity(n).unwrap();
        let mut f1 = vec![0.0; n + 1];
        f1[1] = 1.0;
        let t1 = lp.run(&vec![0.0; n + 1], &f1, None, 0.0).unwrap();
        for k in 0..n {
            assert!((t1.y[k + 1] - h[k]).abs() < 1e-15, "{k}");
        }
        assert!(trial.y[0] != 0.0); // the steady state of f = 1 is not rest
    }

    #[test]
    fn a_constant_reference_is_held_at_rest() {
        let ts = 1e-3;
        let (g, c) = siso(ts);
        let lp = ClosedLoop::new(&g, &c, ts, ts).unwrap();
        let n = 50;
        let t = lp.run(&vec![0.3; n], &vec![0.0; n], None, 0.0).unwrap();
        assert!(
            t.y.iter().all(|y| (y - 0.3).abs() < 1e-12),
            "{:?}",
            &t.y[..3]
        );
        assert!(t.u.iter().all(|u| u.abs() < 1e-9));
    }

    #[test]
    fn the_force_law_sees_the_measured_outputs_and_their_velocities() {
        let ts = 1e-3;
        let (g, c) = siso(ts);
        let lp = ClosedLoop::new(&g, &c, ts, ts).unwrap();
        let n = 20;
        let r: Vec<f64> = (0..n).map(|k| 1e-3 * k as f64).collect();
        let noise: Vec<f64> = (0..n).map(|k| 1e-6 * ((k * 7) % 5) as f64).collect();
        let mut seen = Vec::new();
        let t = lp
            .run_with_force::<PlantError, _>(&r, &vec![0.0; n], Some(&noise), 0.5, |t, y, v| {
                seen.push((t, y[0], v[0]));
                Ok(vec![-0.1 * v[0]])
            })
            .unwrap();
        assert_eq!(seen.len(), n + 1); // once at the steady state, then every sample
        assert_eq!(seen[0].2, 0.0);
        for k in 0..n {
            let (tk, yk, vk) = seen[k + 1];
            assert!((tk - (0.5 + k as f64 * ts)).abs() < 1e-15);
            assert_eq!(yk, t.y[k]);
            let want = if k == 0 {
                0.0
            } else {
                (t.y[k] - t.y[k - 1]) / ts
            };
            assert_eq!(vk, want);
        }
    }

    #[test]
    fn bad_loops_and_inputs_are_named() {
        let ts = 1e-3;
        let (g, c) = siso(ts);
        let err = |e: PlantError| e.to_string();
        let mut d1 = g.clone();
        d1.d[(0, 0)] = 1.0;
        assert!(err(ClosedLoop::new(&d1, &c, ts, ts).unwrap_err()).contains("strictly proper"));
        assert!(err(ClosedLoop::new(&g, &c, ts, 2.0 * ts).unwrap_err()).contains("sample time"));
        let mut neg = c.clone();
        neg.c *= -1.0;
        neg.d *= -1.0;
        let e = err(ClosedLoop::new(&g, &neg, ts, ts).unwrap_err());
        assert!(e.starts_with("G, C: the closed loop is unstable"), "{e}");
        assert!(closed_loop_radius(&g, &neg, ts, ts).unwrap() > 1.0);
        let e = StateSpace::new(
            "G",
            DMatrix::zeros(2, 2),
            DMatrix::zeros(3, 1),
            DMatrix::zeros(1, 2),
            DMatrix::zeros(1, 1),
        )
        .unwrap_err();
        assert!(err(e).contains("got A (2, 2), B (3, 1)"));
        let lp = ClosedLoop::new(&g, &c, ts, ts).unwrap();
        let e = lp
            .run(&[0.0, f64::NAN], &[0.0, 0.0], None, 0.0)
            .unwrap_err();
        assert!(err(e).contains("reference is not finite at channel 0, sample 1"));
        let e = lp
            .run_with_force::<PlantError, _>(&[0.0; 4], &[0.0; 4], None, 0.0, |t, _, _| {
                Ok(if t > 2e-3 { vec![f64::NAN] } else { vec![0.0] })
            })
            .unwrap_err();
        assert!(err(e).contains("force: expected 1 finite values"), "");
    }

    #[test]
    fn divergence_names_the_sample() {
        let ts = 1e-3;
        let (g, c) = siso(ts);
        let lp = ClosedLoop::new(&g, &c, ts, ts).unwrap();
        let n = 60;
        let mut f = vec![0.0; n];
        f[6] = f64::MAX;
        f[7] = -f64::MAX; // u(7) = C_C x_C + D_C e − max: beyond the range
        let e = lp.run(&vec![0.0; n], &f, None, 0.0).unwrap_err();
        let PlantError::LoopDiverged { sample, .. } = e else {
            panic!("{e}")
        };
        assert_eq!(sample, 7, "{e}");
        let msg = format!("the closed loop diverged at sample {sample}: ");
        assert!(e.to_string().starts_with(&msg), "{e}");
        // the samples before are returned finite by a shorter trial
        let t = lp.run(&vec![0.0; sample], &f[..sample], None, 0.0).unwrap();
        assert!(t.y.iter().chain(&t.u).all(|v| v.is_finite()));
    }
}
