//! The sampled closed loop: ZOH plant input with an optional fractional delay, fixed-step
//! RK4, per-axis discrete feedback, saturation, encoder quantisation and seeded noise; and
//! its exact linearisation (process sensitivity J0 = S·G as Markov parameters).

use nalgebra::Vector3;
use rand_chacha::rand_core::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::control::{AxisController, Design};
use crate::error::{invalid_arg, PlantError, Result, AXES};
use crate::model::{rk4_step_ref, sincos_shift, Coulomb, Fidelity, InputMode, Model, State};
use crate::params::Params;

/// Ring buffer of the last plant inputs (age 0 = newest).
#[derive(Debug, Clone)]
pub(crate) struct Ring {
    data: Vec<Vector3<f64>>,
    head: usize,
}

impl Ring {
    pub(crate) fn new(len: usize, fill: Vector3<f64>) -> Self {
        Ring {
            data: vec![fill; len],
            head: 0,
        }
    }
    #[inline]
    pub(crate) fn push(&mut self, u: Vector3<f64>) {
        self.head = if self.head == 0 {
            self.data.len() - 1
        } else {
            self.head - 1
        };
        self.data[self.head] = u;
    }
    #[inline]
    pub(crate) fn get(&self, age: usize) -> Vector3<f64> {
        let i = self.head + age;
        let n = self.data.len();
        self.data[if i >= n { i - n } else { i }]
    }
}

/// Standard normal numbers (ziggurat of `rand_distr`) from ChaCha8, deterministic per
/// (seed, stream).
#[derive(Debug)]
struct Gauss {
    rng: ChaCha8Rng,
}

impl Gauss {
    fn new(seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Gauss { rng }
    }
    #[inline]
    fn next(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }
}

/// Outputs of one closed-loop trial, each flat row-major (n, 3).
#[derive(Debug, Clone, PartialEq)]
pub struct Trial {
    /// Measured outputs [x, y, z] (with quantisation and noise in the realistic fidelity).
    pub y: Vec<f64>,
    /// Tracking error e = r − y.
    pub e: Vec<f64>,
    /// Plant input commanded at each sample, u = sat(C·e + f), before delay and motor mismatch.
    pub u: Vec<f64>,
}

/// The virtual wire bonder: plant model, feedback controllers, simulation settings.
#[derive(Debug, Clone)]
pub struct WireBonder {
    pub(crate) params: Params,
    pub(crate) fidelity: Fidelity,
    pub(crate) input: InputMode,
    pub(crate) seed: u64,
    pub(crate) model: Model,
    pub(crate) controllers: [AxisController; 3],
    pub(crate) sat: [f64; 3],
    pub(crate) delay_int: usize,
    pub(crate) delay_frac: f64,
    pub(crate) ts: f64,
    pub(crate) z_eq: f64,
}

/// The delayed, ZOH-held plant with its RK4 integrator.
#[derive(Debug, Clone)]
struct PlantSim<'a> {
    m: &'a Model,
    s: State,
    /// Ripple angles and their sines/cosines at the last RK4 step start of this sample.
    rip: [[f64; 3]; 3],
    gam: (f64, f64, f64),
    fresh: bool,
    count: u32,
    ring: Ring,
    d_int: usize,
    /// (length, substeps) of the segments within a sample: older input first.
    seg: [(f64, usize); 2],
    frac: bool,
}

impl<'a> PlantSim<'a> {
    fn new(w: &'a WireBonder, s: State, hist: Vector3<f64>) -> Self {
        let ns = w.params.substeps;
        let frac = w.delay_frac > 0.0;
        let seg = if frac {
            let n1 = ((ns as f64 * w.delay_frac).round() as usize).max(1);
            let n2 = ns.saturating_sub(n1).max(1);
            [(w.delay_frac * w.ts, n1), ((1.0 - w.delay_frac) * w.ts, n2)]
        } else {
            [(0.0, 0), (w.ts, ns)]
        };
        PlantSim {
            m: &w.model,
            s,
            rip: [[0.0; 3]; 3],
            gam: (0.0, 0.0, 1.0),
            fresh: true,
            count: 0,
            ring: Ring::new(w.delay_int + 2, hist),
            d_int: w.delay_int,
            seg,
            frac,
        }
    }

    /// Force factor at the current state. The sines of the ripple angles come from a cache
    /// refreshed by direct evaluation every [`REFRESH`] samples and by angle addition in
    /// between (exact to rounding; the refresh bounds the accumulation).
    #[inline(always)]
    fn factor(&mut self) -> [f64; 3] {
        let m = self.m;
        let mut f = m.in_gain;
        if m.ripple == 0.0 {
            return f;
        }
        let a = m.ripple_angles(&self.s);
        for i in 0..3 {
            let (si, ci) = if self.fresh {
                a[i].sin_cos()
            } else {
                sincos_shift(
                    self.rip[0][i],
                    self.rip[1][i],
                    self.rip[2][i],
                    a[i] - self.rip[0][i],
                )
            };
            self.rip[0][i] = a[i];
            self.rip[1][i] = si;
            self.rip[2][i] = ci;
            f[i] *= 1.0 + m.ripple * si;
        }
        f
    }

    /// (γ, sin γ, cos γ) of a recent state, cached like the ripple.
    #[inline(always)]
    fn gamma_ref(&mut self) -> (f64, f64, f64) {
        let g = self.s[2];
        let (sg, cg) = if self.fresh {
            g.sin_cos()
        } else {
            sincos_shift(self.gam.0, self.gam.1, self.gam.2, g - self.gam.0)
        };
        self.gam = (g, sg, cg);
        self.gam
    }

    #[inline(always)]
    fn step(&mut self, u: &Vector3<f64>, h: f64) {
        let fac = self.factor();
        let g = self.gamma_ref();
        self.fresh = false;
        self.s = rk4_step_ref(self.m, &self.s, u, h, &fac, g);
    }

    /// Apply `u` from now on (after the delay) and integrate one sample.
    #[inline]
    fn advance(&mut self, u: Vector3<f64>) {
        self.ring.push(u);
        self.count += 1;
        if self.count >= REFRESH {
            self.count = 0;
            self.fresh = true;
        }
        if self.frac {
            let (h, n) = self.seg[0];
            let uo = self.ring.get(self.d_int + 1);
            let hs = h / n as f64;
            for _ in 0..n {
                self.step(&uo, hs);
            }
        }
        let (h, n) = self.seg[1];
        let un = self.ring.get(self.d_int);
        let hs = h / n as f64;
        for _ in 0..n {
            self.step(&un, hs);
        }
    }
}

/// Samples between direct evaluations of the cached sines and cosines.
const REFRESH: u32 = 16;

/// Round to the nearest integer (ties to even) without a libm call: exact for |x| < 2^51.
#[inline(always)]
fn round_fast(x: f64) -> f64 {
    const M: f64 = 6_755_399_441_055_744.0; // 1.5 · 2^52
    if x.abs() < 1e15 {
        (x + M) - M
    } else {
        x.round()
    }
}

/// Check that a flat row-major signal holds `n` samples of `c` channels, all finite.
pub(crate) fn check_rows(name: &str, x: &[f64], n: usize, c: usize) -> Result<()> {
    milc_core::error::check_signal_shape(name, &[x.len() / c.max(1), c], n, c)?;
    if x.len() != n * c {
        return Err(invalid_arg(
            name,
            format!(
                "expected {} values (n = {n} samples × {c}), got {}",
                n * c,
                x.len()
            ),
        ));
    }
    milc_core::error::check_finite_rows(name, x, c)?;
    Ok(())
}

fn check_signal(name: &str, x: &[f64], n: usize) -> Result<()> {
    check_rows(name, x, n, 3)
}

impl WireBonder {
    /// Build the plant, design the controllers and check that the linearised loop is stable
    /// at the rest position (0, 0, equilibrium z).
    pub fn new(params: Params, fidelity: Fidelity, input: InputMode, seed: u64) -> Result<Self> {
        params.validate()?;
        let model = Model::new(&params, fidelity, input);
        let ts = 1.0 / params.fs;
        let gamma_eq = model
            .equilibrium_gamma()
            .ok_or_else(|| PlantError::InvalidParameter {
                name: "k_gamma".into(),
                message: "no rest position where the pivot spring balances gravity".into(),
            })?;
        let d = Design {
            lead_ratio: params.lead_ratio,
            int_ratio: params.int_ratio,
            lp_ratio: params.lp_ratio,
            lp_zeta: params.lp_zeta,
        };
        let gn = model.in_gain_nominal;
        let controllers = [
            AxisController::design(params.bw_x, gn[0] / model.mx, &d, ts),
            AxisController::design(params.bw_y, gn[1] / model.my, &d, ts),
            AxisController::design(params.bw_z, -model.l * gn[2] / model.inertia, &d, ts),
        ];
        let sat = match input {
            InputMode::Force => [params.fx_max, params.fy_max, params.a * params.fz_max],
            InputMode::Current => [
                params.fx_max / params.kx,
                params.fy_max / params.ky,
                params.fz_max / params.kz,
            ],
        };
        let delay = if fidelity == Fidelity::Realistic && params.delay_on {
            params.delay_samples
        } else {
            0.0
        };
        let delay_int = delay.floor() as usize;
        let mut delay_frac = delay - delay_int as f64;
        if delay_frac < 1e-12 {
            delay_frac = 0.0;
        }
        let w = WireBonder {
            params,
            fidelity,
            input,
            seed,
            model,
            controllers,
            sat,
            delay_int,
            delay_frac,
            ts,
            z_eq: 0.0,
        };
        let w = WireBonder {
            z_eq: -w.model.l * gamma_eq,
            ..w
        };
        // Stable at rest and while sliding (the less damped of the two).
        let eq = Vector3::new(0.0, 0.0, w.z_eq);
        w.check_stable(&eq, Coulomb::Sliding)?;
        w.check_stable(&eq, Coulomb::Rest)?;
        Ok(w)
    }

    pub fn params(&self) -> &Params {
        &self.params
    }
    pub fn fidelity(&self) -> Fidelity {
        self.fidelity
    }
    pub fn input(&self) -> InputMode {
        self.input
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    pub fn fs(&self) -> f64 {
        self.params.fs
    }
    pub fn model(&self) -> &Model {
        &self.model
    }
    /// The designed controllers (state at rest).
    pub fn controllers(&self) -> &[AxisController; 3] {
        &self.controllers
    }
    /// Saturation limits in input units.
    pub fn saturation(&self) -> [f64; 3] {
        self.sat
    }
    /// The input delay in samples actually used (0 in the rigid fidelity).
    pub fn delay(&self) -> f64 {
        self.delay_int as f64 + self.delay_frac
    }

    /// Z of the bond tip at rest, where pivot spring and gravity balance.
    pub fn equilibrium_z(&self) -> f64 {
        self.z_eq
    }

    /// One closed-loop trial. `r` and `f` are flat row-major (n, 3): reference positions
    /// [rx, ry, rz] and feedforward added to the controller output at the plant input.
    /// `trial` selects the noise stream (same seed and trial → same result).
    ///
    /// The trial starts at rest at r(0) with the loop in steady state given f(0): the
    /// integrators hold the input that keeps the plant at rest there.
    pub fn run(&self, r: &[f64], f: &[f64], trial: u64) -> Result<Trial> {
        let n = r.len() / 3;
        if n == 0 {
            return Err(invalid_arg("reference", "needs at least one sample"));
        }
        check_signal("reference", r, n)?;
        check_signal("f", f, n)?;
        let m = &self.model;
        let s0 = m.rest_state(&Vector3::new(r[0], r[1], r[2]));
        let hold = m.hold_input(&s0);
        for i in 0..3 {
            if hold[i].abs() > self.sat[i] {
                return Err(invalid_arg(
                    "reference",
                    format!(
                        "holding axis {} at rest at r(0) needs input {:.4} beyond the saturation {:.4}",
                        AXES[i], hold[i], self.sat[i]
                    ),
                ));
            }
        }
        let mut ctrl = self.controllers.clone();
        for i in 0..3 {
            ctrl[i].set_rest_output(hold[i] - f[i]);
        }
        let mut plant = PlantSim::new(self, s0, hold);
        let real = self.fidelity == Fidelity::Realistic;
        let quant = real && self.params.quantization_on;
        let noise_std = if real && self.params.noise_on {
            self.params.noise_std
        } else {
            0.0
        };
        let res = self.params.encoder_res;
        let inv_res = 1.0 / res;
        let mut gauss = Gauss::new(self.seed, trial);
        let max_err = self.params.max_error;
        let mut out = Trial {
            y: vec![0.0; 3 * n],
            e: vec![0.0; 3 * n],
            u: vec![0.0; 3 * n],
        };
        for k in 0..n {
            let mut y = m.output(&plant.s);
            if noise_std > 0.0 {
                for i in 0..3 {
                    y[i] += noise_std * gauss.next();
                }
            }
            if quant {
                for i in 0..3 {
                    y[i] = round_fast(y[i] * inv_res) * res;
                }
            }
            let mut u = Vector3::zeros();
            for i in 0..3 {
                let e = r[3 * k + i] - y[i];
                if e.abs() > max_err || e.is_nan() {
                    return Err(PlantError::Diverged {
                        axis: AXES[i],
                        sample: k,
                        message: if e.is_finite() {
                            format!(
                                "|r − y| = {:.3e} m exceeds max_error = {max_err:e} m",
                                e.abs()
                            )
                        } else {
                            "the state is not finite".to_string()
                        },
                    });
                }
                let uc = ctrl[i].step(e) + f[3 * k + i];
                u[i] = uc.clamp(-self.sat[i], self.sat[i]);
                out.y[3 * k + i] = y[i];
                out.e[3 * k + i] = e;
                out.u[3 * k + i] = u[i];
            }
            plant.advance(u);
        }
        Ok(out)
    }

    /// Open-loop simulation: plant input `u` (flat (n, 3), held over each sample, delayed in
    /// the realistic fidelity) from the state `x0 = [x, y, γ, ẋ, ẏ, γ̇]` (flexible modes at
    /// rest). Returns the noise-free outputs [x, y, z] at t = k·Ts, k = 0..n (n + 1 rows).
    pub fn simulate_open_loop(&self, u: &[f64], x0: [f64; 6]) -> Result<Vec<f64>> {
        let n = u.len() / 3;
        check_signal("u", u, n)?;
        if let Some(i) = x0.iter().position(|v| !v.is_finite()) {
            return Err(invalid_arg("x0", format!("not finite at index {i}")));
        }
        let mut s = State::zeros();
        for i in 0..6 {
            s[i] = x0[i];
        }
        let hist = if n > 0 {
            Vector3::new(u[0], u[1], u[2])
        } else {
            Vector3::zeros()
        };
        let mut plant = PlantSim::new(self, s, hist);
        let mut y = Vec::with_capacity(3 * (n + 1));
        for k in 0..=n {
            let o = self.model.output(&plant.s);
            if let Some(i) = (0..3).find(|&i| !o[i].is_finite()) {
                return Err(PlantError::Diverged {
                    axis: AXES[i],
                    sample: k,
                    message: "the state is not finite".into(),
                });
            }
            y.extend_from_slice(o.as_slice());
            if k < n {
                plant.advance(Vector3::new(u[3 * k], u[3 * k + 1], u[3 * k + 2]));
            }
        }
        Ok(y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wb(fid: Fidelity) -> WireBonder {
        WireBonder::new(Params::default(), fid, InputMode::Force, 7).unwrap()
    }

    fn hold(w: &WireBonder, n: usize) -> Vec<f64> {
        let z = w.equilibrium_z();
        (0..n).flat_map(|_| [1e-3, -2e-3, z]).collect()
    }

    #[test]
    fn rest_stays_at_rest() {
        for fid in [Fidelity::Rigid, Fidelity::Realistic] {
            let w = wb(fid);
            let r = hold(&w, 2000);
            let p = Params {
                noise_on: false,
                quantization_on: false,
                ..w.params().clone()
            };
            let w = WireBonder::new(p, fid, InputMode::Force, 0).unwrap();
            let t = w.run(&r, &vec![0.0; r.len()], 0).unwrap();
            let emax = t.e.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            assert!(emax < 1e-12, "{fid:?}: {emax}");
        }
    }

    #[test]
    fn realistic_defaults_are_stable() {
        let w = wb(Fidelity::Realistic);
        for c in [Coulomb::Sliding, Coulomb::Rest] {
            let rho = w
                .spectral_radius(&Vector3::new(0.0, 0.0, w.equilibrium_z()), c)
                .unwrap();
            assert!(rho < 0.9995, "{c:?}: {rho}");
        }
        let w = WireBonder::new(
            Params::default(),
            Fidelity::Realistic,
            InputMode::Current,
            0,
        )
        .unwrap();
        let eq = Vector3::new(0.0, 0.0, w.equilibrium_z());
        assert!(w.spectral_radius(&eq, Coulomb::Sliding).unwrap() < 1.0);
    }

    #[test]
    fn pulse_response_matches_process_sensitivity() {
        for fid in [Fidelity::Rigid, Fidelity::Realistic] {
            let p = Params {
                noise_on: false,
                quantization_on: false,
                ..Params::default()
            };
            let w = WireBonder::new(p, fid, InputMode::Force, 0).unwrap();
            let n = 600;
            let pos = Vector3::new(0.0, 0.0, w.equilibrium_z());
            // tiny pulses at rest: the smoothed Coulomb friction acts as its slope at v = 0
            let h = w.process_sensitivity(n, &pos, Coulomb::Rest).unwrap();
            let r: Vec<f64> = (0..n + 5).flat_map(|_| [0.0, 0.0, pos[2]]).collect();
            let base = w.run(&r, &vec![0.0; r.len()], 0).unwrap();
            for j in 0..3 {
                let eps = [1e-3, 1e-3, 1e-5][j];
                let mut f = vec![0.0; r.len()];
                f[5 * 3 + j] = eps;
                let t = w.run(&r, &f, 0).unwrap();
                for i in 0..3 {
                    let hij = &h[(i * 3 + j) * n..(i * 3 + j + 1) * n];
                    let peak = hij.iter().fold(0.0f64, |a, b| a.max(b.abs()));
                    let mut err = 0.0f64;
                    for k in 0..n {
                        let d = (t.y[(k + 5) * 3 + i] - base.y[(k + 5) * 3 + i]) / eps;
                        err = err.max((d - hij[k]).abs());
                    }
                    if i == j {
                        assert!(peak > 0.0);
                    }
                    let scale = h[(j * 3 + j) * n..(j * 3 + j + 1) * n]
                        .iter()
                        .fold(0.0f64, |a, b| a.max(b.abs()));
                    assert!(
                        err <= 1e-4 * scale,
                        "{fid:?} h{i}{j}: err {err:e} vs peak {scale:e}"
                    );
                }
            }
        }
    }

    #[test]
    fn sliding_linearisation_matches_a_pulse_on_a_moving_stage() {
        // X scans at 50 mm/s (25 v_c): a pulse on f_x sees no Coulomb damping; the
        // linearisation at rest (fc/v_c = 200 N·s/m against kv = 8) is far off. (The force
        // ripple, off here, makes a moving stage time-varying by ±1 %.)
        let p = Params {
            noise_on: false,
            quantization_on: false,
            ripple_on: false,
            ..Params::default()
        };
        let w = WireBonder::new(p, Fidelity::Realistic, InputMode::Force, 0).unwrap();
        let (n, k0, v) = (600, 3000, 0.05);
        let pos = Vector3::new(0.0, 0.0, w.equilibrium_z());
        let len = k0 + n;
        let r: Vec<f64> = (0..len)
            .flat_map(|k| [v * k as f64 / w.fs(), 0.0, pos[2]])
            .collect();
        let base = w.run(&r, &vec![0.0; r.len()], 0).unwrap();
        let eps = 1e-3;
        let mut f = vec![0.0; r.len()];
        f[k0 * 3] = eps;
        let t = w.run(&r, &f, 0).unwrap();
        let err = |c: Coulomb| {
            let h = w.process_sensitivity(n, &pos, c).unwrap();
            let peak = h[..n].iter().fold(0.0f64, |a, b| a.max(b.abs()));
            (0..n)
                .map(|k| ((t.y[(k0 + k) * 3] - base.y[(k0 + k) * 3]) / eps - h[k]).abs())
                .fold(0.0f64, f64::max)
                / peak
        };
        let (sliding, rest) = (err(Coulomb::Sliding), err(Coulomb::Rest));
        // measured: 1.4e-5 sliding (RK4 vs the exact ZOH), 0.13 at rest
        assert!(sliding <= 1e-4, "sliding: {sliding:e}");
        assert!(rest >= 0.05, "rest: {rest:e} vs sliding {sliding:e}");
    }

    #[test]
    fn unstable_gains_are_rejected_with_the_axis() {
        let p = Params {
            bw_z: 700.0,
            lp_ratio: 3.0,
            ..Params::default()
        };
        let e = WireBonder::new(p, Fidelity::Realistic, InputMode::Force, 0).unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, PlantError::UnstableLoop { axis: "Z", .. }),
            "{msg}"
        );
    }

    #[test]
    fn divergence_names_axis_and_sample() {
        let w = wb(Fidelity::Rigid);
        let r = hold(&w, 500);
        let mut f = vec![0.0; r.len()];
        for k in 10..500 {
            f[3 * k + 1] = 1e6; // saturates at fy_max: a constant 300 N push
        }
        let Err(e) = w.run(&r, &f, 0) else {
            panic!("no divergence")
        };
        assert!(matches!(e, PlantError::Diverged { axis: "Y", .. }), "{e}");
        let mut bad = r.clone();
        bad[7] = f64::NAN;
        let e = w.run(&bad, &vec![0.0; r.len()], 0).unwrap_err();
        assert!(e.to_string().contains("channel 1, sample 2"), "{e}");
    }

    #[test]
    fn seeded_noise_is_deterministic() {
        let w = wb(Fidelity::Realistic);
        let r = hold(&w, 300);
        let f = vec![0.0; r.len()];
        let a = w.run(&r, &f, 3).unwrap();
        let b = wb(Fidelity::Realistic).run(&r, &f, 3).unwrap();
        let c = w.run(&r, &f, 4).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.y, c.y);
    }

    #[test]
    fn equilibrium_balances_spring_and_gravity() {
        for fid in [Fidelity::Rigid, Fidelity::Realistic] {
            let w = wb(fid);
            let g = -w.equilibrium_z() / w.params().l;
            assert!(w.model().hold_torque(g).abs() < 1e-12);
            assert!(g > 0.01 && g < 0.05, "{g}");
        }
    }

    #[test]
    fn rigid_open_loop_matches_inverse_dynamics() {
        // Constant acceleration of X from rest: x = a t²/2 exactly (RK4 is exact here).
        let w = wb(Fidelity::Rigid);
        let mx = w.model().mx;
        let g = -w.equilibrium_z() / w.params().l;
        let u: Vec<f64> = (0..100).flat_map(|_| [mx * 2.0, 0.0, 0.0]).collect();
        let y = w
            .simulate_open_loop(&u, [0.0, 0.0, g, 0.0, 0.0, 0.0])
            .unwrap();
        let t = 100.0 / w.fs();
        assert!((y[300] - t * t).abs() < 1e-14);
        assert!((y[302] - w.equilibrium_z()).abs() < 1e-13);
    }
}
