//! Water-content laws of the paper: radius (Eq. 8), density (Eq. 11), alpha (Eqs. 10, 12),
//! bond strength and modulus (Eqs. 15, 16, via `Scene::laws`), and the laboratory's
//! macroscopic strength and modulus that the tensile tests are held against (Eqs. 13, 14).
//! Pure functions, SI out except where a name says its unit. The laws read the scene; the
//! scene, a plain description, knows nothing of them.

use crate::scene::{Drying, ExpLaw, Scene};

/// Density of water, kg/m^3.
pub const RHO_WATER: f64 = 1000.0;

/// Eq. 11: saturated density (kg/m^3) at gravimetric water content `w_pct`.
/// rho_sat = (1 + w) / (1/(Gs rho_w) + w/rho_w), w as a fraction.
pub fn saturated_density(w_pct: f64, gs: f64) -> f64 {
    let w = w_pct / 100.0;
    (1.0 + w) / (1.0 / (gs * RHO_WATER) + w / RHO_WATER)
}

/// Eq. 12: final volumetric strain of a saturated sample drying from w0 to wf.
pub fn final_volumetric_strain(d: &Drying) -> f64 {
    let v = |w_pct: f64| 1.0 / d.specific_gravity + w_pct / 100.0;
    1.0 - v(d.w_final_pct) / v(d.w_initial_pct)
}

/// Eq. 10: alpha = -ln(1 - eps_vf) / 2, with eps_vf from Eq. 12.
pub fn alpha_from_mass_balance(d: &Drying) -> f64 {
    -0.5 * (1.0 - final_volumetric_strain(d)).ln()
}

impl Scene {
    /// The shrinkage parameter in use: given, or from Eqs. 10 and 12.
    pub fn alpha(&self) -> f64 {
        self.drying
            .alpha
            .unwrap_or_else(|| alpha_from_mass_balance(&self.drying))
    }
}

/// Eq. 8: radius factor R/R0 = exp(-alpha (w0 - w)/(w0 - wf)).
pub fn radius_factor(alpha: f64, w0: f64, wf: f64, w: f64) -> f64 {
    (-alpha * (w0 - w) / (w0 - wf)).exp()
}

/// Eq. 9: volumetric strain of freely shrinking 2D particles at w.
pub fn volumetric_strain(alpha: f64, w0: f64, wf: f64, w: f64) -> f64 {
    1.0 - (-2.0 * alpha * (w0 - w) / (w0 - wf)).exp()
}

/// Material laws of one scene, evaluated in SI.
#[derive(Debug, Clone, Copy)]
pub struct Material {
    pub alpha: f64,
    pub w0: f64,
    pub wf: f64,
    pub gs: f64,
    tn: ExpLaw,
    ec: ExpLaw,
}

impl Material {
    pub fn new(scene: &Scene) -> Self {
        Material {
            alpha: scene.alpha(),
            w0: scene.drying.w_initial_pct,
            wf: scene.drying.w_final_pct,
            gs: scene.drying.specific_gravity,
            tn: scene.laws.tn,
            ec: scene.laws.ec,
        }
    }

    /// Tensile (= shear) bond strength of a soil-soil bond, N (Eq. 15).
    pub fn tn(&self, w_pct: f64) -> f64 {
        self.tn.eval(w_pct)
    }

    /// Effective modulus Ec, Pa (Eq. 16 is in MPa).
    pub fn ec(&self, w_pct: f64) -> f64 {
        self.ec.eval(w_pct) * 1.0e6
    }

    /// R/R0 at water content w (Eq. 8).
    pub fn radius_factor(&self, w_pct: f64) -> f64 {
        radius_factor(self.alpha, self.w0, self.wf, w_pct)
    }

    /// Saturated density, kg/m^3 (Eq. 11).
    pub fn density(&self, w_pct: f64) -> f64 {
        saturated_density(w_pct, self.gs)
    }
}

/// Normal stiffness of a ball-ball contact (Eqs. 3-4), N/m per metre of thickness:
/// kn = A Ec / L with A = 2 min(R1,R2) t, L = R1 + R2, t = 1 m.
#[inline(always)]
pub fn kn_ball_ball(r1: f64, r2: f64, ec: f64) -> f64 {
    2.0 * r1.min(r2) * ec / (r1 + r2)
}

/// Normal stiffness of a ball-wall contact (Eq. 4: r = R1, L = R1): kn = 2 Ec t.
#[inline(always)]
pub fn kn_ball_wall(ec: f64) -> f64 {
    2.0 * ec
}

/// The paper's macroscopic tensile strength, Eq. 13: 680.143 exp(-0.124 w) kPa.
pub fn paper_sigma_t_kpa(w_pct: f64) -> f64 {
    680.143 * (-0.124 * w_pct).exp()
}

/// The paper's macroscopic modulus, Eq. 14: 0.736 + 229.3 exp(-0.270 w) MPa.
pub fn paper_e_mpa(w_pct: f64) -> f64 {
    0.736 + 229.3 * (-0.270 * w_pct).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_laws_at_the_baseline() {
        // Eq. 13 at 26.2 %: 680.143 exp(-3.2488) = 680.143 * 0.038826 = 26.41 kPa.
        assert!((paper_sigma_t_kpa(26.2) - 26.41).abs() < 0.01);
        // Eq. 14 at 26.2 %: 0.736 + 229.3 exp(-7.074) = 0.736 + 229.3 * 8.4722e-4 = 0.930 MPa.
        assert!((paper_e_mpa(26.2) - 0.930).abs() < 0.001);
    }

    // Table 2 of the paper, checked against the laws it derives from.
    #[test]
    fn table_2_values() {
        let s = Scene::default();
        let m = Material::new(&s);
        // Eq. 11 at w = 26.2 %: 1.262 / (1/2730 + 0.262/1000) = 1.262 / 6.2830e-4 = 2008.6.
        assert!(
            (m.density(26.2) - 2008.0).abs() < 1.0,
            "{}",
            m.density(26.2)
        );
        // At 16.4 %: 1.164 / (3.6630e-4 + 1.64e-4) = 1.164 / 5.3030e-4 = 2195.0.
        assert!(
            (m.density(16.4) - 2195.0).abs() < 1.0,
            "{}",
            m.density(16.4)
        );
        // Eq. 12: 1 - 0.53030/0.62830 = 0.15598 -> Table 2's 0.156.
        let eps = final_volumetric_strain(&s.drying);
        assert!((eps - 0.156).abs() < 5e-4, "{eps}");
        // Eq. 10: -ln(0.84402)/2 = 0.08479 -> 0.085.
        assert!((m.alpha - 0.085).abs() < 5e-4, "{}", m.alpha);
        // Mean radius 0.300 mm -> 0.300 exp(-0.08479) = 0.2756 mm (Table 2: 0.276).
        assert!((0.300 * m.radius_factor(16.4) - 0.276).abs() < 5e-4);
        // Eq. 9 at the end reproduces eps_vf (the model's mass balance is consistent).
        assert!((volumetric_strain(m.alpha, 26.2, 16.4, 16.4) - eps).abs() < 1e-12);
        // Eq. 16: 0.5 + 200.3 exp(-7.074) = 0.5 + 0.1697 = 0.670 MPa; at 16.4: 2.892 MPa.
        assert!((m.ec(26.2) / 1e6 - 0.67).abs() < 0.005, "{}", m.ec(26.2));
        assert!((m.ec(16.4) / 1e6 - 2.89).abs() < 0.005, "{}", m.ec(16.4));
        // Eq. 15: 150.623 exp(-3.2488) = 5.849 N; at 16.4: 150.623 exp(-2.0336) = 19.71 N.
        assert!((m.tn(26.2) - 5.84).abs() < 0.01, "{}", m.tn(26.2));
        assert!((m.tn(16.4) - 19.71).abs() < 0.01, "{}", m.tn(16.4));
    }

    #[test]
    fn stiffness_of_equal_balls_is_ec_times_thickness() {
        // A = 2 R t, L = 2 R: kn = Ec t for equal radii, whatever R.
        assert!((kn_ball_ball(3e-4, 3e-4, 1e6) - 1e6).abs() < 1e-6);
        // Unequal: 2 * 0.27 / 0.60 = 0.9 of Ec.
        assert!((kn_ball_ball(2.7e-4, 3.3e-4, 1e6) - 0.9e6).abs() < 1e-3);
        assert_eq!(kn_ball_wall(1e6), 2e6);
    }
}
