//! Borello's discontinuous dry-friction and end-of-travel algorithm for one lumped mass.
//!
//! The four cases are handled explicitly (stopped and stays, stopped and breaks away, moving and keeps moving,
//! moving and must stop); the stick test is an exact `v == 0.0`, which works because both the stop rule and the
//! end-of-travel rule set the velocity to exactly zero. No velocity threshold needs tuning (unlike Karnopp).
//!
//! One refinement over the reference script: the hydraulic "damping" of the mass (the pressure drop caused by the
//! flow the mass's own motion draws, `B*v`) is integrated implicitly. For the servovalve spool it has a time
//! constant of ~2 us, below the 10 us step, and an explicit update would diverge. The drive is affine in velocity
//! with saturation, `sat(f0 - b*v, +/-fmax)`, so the implicit update has a closed form on each branch.

/// Per-run constants of one mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mass {
    /// Step divided by mass, s/kg.
    pub dt_over_m: f64,
    /// Integration step, s.
    pub dt: f64,
    /// Velocity-proportional term of the (saturating) drive, N*s/m.
    pub b: f64,
    /// Viscous friction outside the saturation, N*s/m.
    pub c: f64,
    /// Half travel between the end stops, m.
    pub x_max: f64,
    /// `1/(1 + dt/m*(b + c))`, cached by [`Mass::new`] and [`Mass::set_b`].
    inv_unsat: f64,
    /// `1/(1 + dt/m*c)`, cached.
    inv_sat: f64,
}

impl Mass {
    /// A mass `m` kg integrated with step `dt` s, drive damping `b` N*s/m, viscous `c` N*s/m, stops at `x_max` m.
    pub fn new(m: f64, dt: f64, b: f64, c: f64, x_max: f64) -> Self {
        let dt_over_m = dt / m;
        Mass {
            dt_over_m,
            dt,
            b,
            c,
            x_max,
            inv_unsat: 1.0 / (1.0 + dt_over_m * (b + c)),
            inv_sat: 1.0 / (1.0 + dt_over_m * c),
        }
    }

    /// Velocity after one step of a mass with no dry friction and no saturation under drive `f0 - b*v`:
    /// `(v + dt/m*f0) / (1 + dt/m*(b + c))`, with the cached reciprocal.
    #[inline(always)]
    pub fn free_velocity(&self, v: f64, f0: f64) -> f64 {
        (v + self.dt_over_m * f0) * self.inv_unsat
    }

    /// Changes the drive damping (e.g. when the supply pressure changes).
    pub fn set_b(&mut self, b: f64) {
        self.b = b;
        self.inv_unsat = 1.0 / (1.0 + self.dt_over_m * (b + self.c));
    }
}

/// Dry-friction levels for one step, all magnitudes in N.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Kinetic friction while moving in +x.
    pub dyn_pos: f64,
    /// Kinetic friction while moving in -x.
    pub dyn_neg: f64,
    /// Largest friction resisting breakaway towards +x.
    pub stat_pos: f64,
    /// Largest friction resisting breakaway towards -x.
    pub stat_neg: f64,
}

impl Friction {
    /// Load-independent friction (the spool).
    pub fn symmetric(dynamic: f64, stat: f64) -> Self {
        Friction { dyn_pos: dynamic, dyn_neg: dynamic, stat_pos: stat, stat_neg: stat }
    }

    /// Load-dependent friction of a transmission with efficiencies `eta_o` (opposing) and `eta_a` (aiding) under
    /// external load `load` N (positive opposes +x), static/dynamic ratio `fsd`; Borello and Dalla Vedova (2010).
    pub fn with_load(fd: f64, fsd: f64, eta_o: f64, eta_a: f64, load: f64) -> Self {
        let l = load.abs();
        let opposing = fd + (1.0 / eta_o - 1.0) * l;
        let aiding = fd + (1.0 - eta_a) * l;
        if load > 0.0 {
            Friction { dyn_pos: opposing, dyn_neg: aiding, stat_pos: fsd * opposing, stat_neg: fsd * aiding }
        } else {
            Friction { dyn_pos: aiding, dyn_neg: opposing, stat_pos: fsd * aiding, stat_neg: fsd * opposing }
        }
    }
}

/// Advances position `x` (m) and velocity `v` (m/s) by one step.
///
/// Forces: drive `sat(f0 - m.b*v, +/-fmax)`, viscous `-m.c*v`, external `-load`, dry friction by Borello's rule.
#[inline(always)]
pub fn step(x: &mut f64, v: &mut f64, m: &Mass, f0: f64, fmax: f64, load: f64, fr: &Friction) {
    let ff = if *v == 0.0 {
        // Stopped: sticks while the active force stays inside the static band.
        let act = f0.clamp(-fmax, fmax) - load;
        if act <= fr.stat_pos && act >= -fr.stat_neg {
            return;
        }
        if act > 0.0 {
            fr.stat_pos
        } else {
            -fr.stat_neg
        }
    } else if *v > 0.0 {
        fr.dyn_pos
    } else {
        -fr.dyn_neg
    };
    let mut v1 = (*v + m.dt_over_m * (f0 - load - ff)) * m.inv_unsat;
    let drive = f0 - m.b * v1;
    if drive > fmax {
        v1 = (*v + m.dt_over_m * (fmax - load - ff)) * m.inv_sat;
    } else if drive < -fmax {
        v1 = (*v + m.dt_over_m * (-fmax - load - ff)) * m.inv_sat;
    }
    // Velocity reversal inside the step: the mass stops (and is tested for sticking next step).
    if *v != 0.0 && *v * v1 < 0.0 {
        v1 = 0.0;
    }
    let mut x1 = *x + v1 * m.dt;
    // Fully inelastic end of travel.
    if x1 >= m.x_max {
        x1 = m.x_max;
        v1 = 0.0;
    } else if x1 <= -m.x_max {
        x1 = -m.x_max;
        v1 = 0.0;
    }
    *x = x1;
    *v = v1;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn demo_mass() -> Mass {
        // Borello's demo values [S7]: M = 2 kg, C = 50 N*s/m, dt = 1e-5 s, XM = 1.25.
        Mass::new(2.0, 1e-5, 0.0, 50.0, 1.25)
    }

    #[test]
    fn sticks_below_static_and_breaks_away_above() {
        let m = demo_mass();
        let fr = Friction::symmetric(1.0, 2.0);
        let (mut x, mut v) = (0.0, 0.0);
        for _ in 0..10_000 {
            step(&mut x, &mut v, &m, 1.9, f64::INFINITY, 0.0, &fr);
        }
        assert_eq!((x, v), (0.0, 0.0), "1.9 N < FSD*FDJ = 2 N must not move the mass");
        for _ in 0..10_000 {
            step(&mut x, &mut v, &m, 2.1, f64::INFINITY, 0.0, &fr);
        }
        assert!(v > 0.0 && x > 0.0);
        // Terminal velocity under kinetic friction: (2.1 - 1)/50.
        for _ in 0..200_000 {
            step(&mut x, &mut v, &m, 2.1, f64::INFINITY, 0.0, &fr);
        }
        assert!((v - 1.1 / 50.0).abs() < 1e-6, "v = {v}");
    }

    #[test]
    fn spring_mass_comes_to_rest_off_centre() {
        // A mass on a spring released from 0.1 m stops inside the static band |x| <= FSD*FDJ/K and stays there.
        let m = Mass::new(2.0, 1e-5, 0.0, 5.0, 1.25);
        let fr = Friction::symmetric(1.0, 2.0);
        let (mut x, mut v) = (0.1_f64, 0.0);
        for _ in 0..500_000 {
            let f0 = -1000.0 * x;
            step(&mut x, &mut v, &m, f0, f64::INFINITY, 0.0, &fr);
        }
        assert_eq!(v, 0.0, "stuck exactly");
        assert!(x.abs() <= 2.0 / 1000.0 + 1e-12 && x.abs() > 0.0, "x = {x}");
    }

    #[test]
    fn end_stop_holds() {
        let m = demo_mass();
        let fr = Friction::symmetric(0.0, 0.0);
        let (mut x, mut v) = (1.2, 0.0);
        for _ in 0..100_000 {
            step(&mut x, &mut v, &m, 100.0, f64::INFINITY, 0.0, &fr);
            assert!(x <= 1.25);
        }
        assert_eq!((x, v), (1.25, 0.0));
    }

    #[test]
    fn opposing_load_raises_friction_more_than_aiding() {
        let f = Friction::with_load(1.0, 2.0, 0.85, 0.6, 10.0);
        assert!((f.dyn_pos - (1.0 + (1.0 / 0.85 - 1.0) * 10.0)).abs() < 1e-12);
        assert!((f.dyn_neg - (1.0 + 0.4 * 10.0)).abs() < 1e-12);
        let g = Friction::with_load(1.0, 2.0, 0.85, 0.6, -10.0);
        assert_eq!((g.dyn_pos, g.dyn_neg), (f.dyn_neg, f.dyn_pos));
    }

    #[test]
    fn stiff_hydraulic_damping_is_stable() {
        // dt*b/m = 20: an explicit update would diverge; the implicit one settles on f0/b.
        let m = Mass::new(0.005, 1e-5, 10_000.0, 0.0, 1.0);
        let fr = Friction::symmetric(0.0, 0.0);
        let (mut x, mut v) = (0.0, 0.0);
        for _ in 0..100 {
            step(&mut x, &mut v, &m, 100.0, f64::INFINITY, 0.0, &fr);
        }
        assert!((v - 0.01).abs() < 1e-9, "v = {v}");
    }
}
