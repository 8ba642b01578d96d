//! Planar 3R hip/knee/ankle robot of `limb3_pffc_gam2024.txt` (DH table 1: `alpha = d = 0`,
//! `a_i = l_i`), eq. (4) and (8): `M(q) q'' + C(q, q') q' + G(q) + K q + F(q') = tau`.
//!
//! Conventions (`shared/design/models.md`): base frame x forward, y up, gravity `(0, -9.81)` by
//! default; `theta_1` from the base x axis, `theta_2`, `theta_3` relative to the previous link.
//! Links are described by mass, length, centre-of-mass distance from the proximal joint and
//! inertia about the centre of mass, so a payload fixed to a link (a hanging mass) folds into that
//! link exactly, see [`Link::with_point_mass`].
//!
//! The closed form below is the Lagrangian one: with absolute link angles `phi_i = q_1 + .. + q_i`
//! the inertia matrix depends only on `cos q2`, `cos q3` and `cos (q2 + q3)`, and the Coriolis
//! matrix comes from the Christoffel symbols of `M`, so `M' - 2C` is skew-symmetric by
//! construction. The tests check every term against a separately written recursive
//! Newton-Euler and against numbers from Pinocchio (`tools/pinocchio_reference.py`).

use nalgebra::{Matrix2x3, Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::friction::JointFriction;
use super::STANDARD_GRAVITY;

/// Joint names in chain order; index 0 is the hip.
pub const JOINT_NAMES: [&str; 3] = ["hip", "knee", "ankle"];

/// Mass properties of one link of the planar chain.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Link {
    pub mass_kg: f64,
    pub length_m: f64,
    /// Distance of the centre of mass from the link's proximal joint, along the link.
    pub com_m: f64,
    /// Moment of inertia about the centre of mass, normal to the plane.
    pub inertia_kgm2: f64,
}

impl Link {
    /// A uniform rod: centre of mass at `l / 2`, `I_zz = m l^2 / 12` about it (models.md).
    pub fn uniform_rod(mass_kg: f64, length_m: f64) -> Self {
        Self {
            mass_kg,
            length_m,
            com_m: length_m / 2.0,
            inertia_kgm2: mass_kg * length_m * length_m / 12.0,
        }
    }

    /// The same link carrying a point mass rigidly fixed at `at_m` along it (parallel-axis
    /// theorem), so a payload changes `M`, `C` and `G` exactly instead of being a force only.
    pub fn with_point_mass(self, mass_kg: f64, at_m: f64) -> Self {
        let total = self.mass_kg + mass_kg;
        if mass_kg == 0.0 || total <= 0.0 {
            return self;
        }
        let com = (self.mass_kg * self.com_m + mass_kg * at_m) / total;
        let inertia_about_joint =
            self.inertia_kgm2 + self.mass_kg * self.com_m * self.com_m + mass_kg * at_m * at_m;
        Self {
            mass_kg: total,
            length_m: self.length_m,
            com_m: com,
            inertia_kgm2: inertia_about_joint - total * com * com,
        }
    }
}

/// Parameters of the limb robot. `Default` gives the seed's Table 2 with uniform rods, the
/// friction defaults of [`JointFriction::seed_defaults`] and no joint elasticity.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Limb3Params {
    pub links: [Link; 3],
    /// Gravity in the base frame.
    pub gravity_mps2: [f64; 2],
    pub friction: [JointFriction; 3],
    /// Diagonal of `K` in eq. (8): joint elasticity (cables, gear compliance), Nm/rad.
    pub stiffness_nm_per_rad: [f64; 3],
}

impl Default for Limb3Params {
    fn default() -> Self {
        Self {
            links: [
                Link::uniform_rod(0.650, 0.310),
                Link::uniform_rod(0.650, 0.305),
                Link::uniform_rod(0.152, 0.190),
            ],
            gravity_mps2: [0.0, -STANDARD_GRAVITY],
            friction: JointFriction::seed_defaults(),
            stiffness_nm_per_rad: [0.0; 3],
        }
    }
}

/// A point fixed on one link: `link` 0..3, `distance_m` from that link's proximal joint.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkPoint {
    pub link: usize,
    pub distance_m: f64,
}

/// Precomputed dynamic constants of the chain. Every method is allocation-free.
#[derive(Clone, Copy, Debug)]
pub struct Limb3 {
    params: Limb3Params,
    // Constant parts of M (see module docs).
    a11: f64,
    a12: f64,
    a13: f64,
    // Coefficients of cos q2, cos (q2 + q3) and cos q3 in M.
    p1: f64,
    p2: f64,
    p3: f64,
    /// First moment of everything distal to joint n about joint n, projected on link n.
    weight_moment: [f64; 3],
}

/// Sines and cosines of a configuration, shared by the terms evaluated at one `q`.
#[derive(Clone, Copy, Debug)]
pub struct Pose {
    /// `cos`, `sin` of the absolute link angles `phi_1..phi_3`.
    c_abs: [f64; 3],
    s_abs: [f64; 3],
    c2: f64,
    s2: f64,
    c3: f64,
    s3: f64,
    c23: f64,
    s23: f64,
}

impl Pose {
    /// `sin` and `cos` of link `n`'s absolute angle.
    pub fn link_sin_cos(&self, n: usize) -> (f64, f64) {
        (self.s_abs[n.min(2)], self.c_abs[n.min(2)])
    }

    /// Three `sin_cos` calls; the sums follow from the angle-addition formulas, which are
    /// exact to rounding and halve the cost of every dynamics evaluation.
    pub fn new(q: &Vector3<f64>) -> Self {
        let (s1, c1) = q[0].sin_cos();
        let (s2, c2) = q[1].sin_cos();
        let (s3, c3) = q[2].sin_cos();
        let s23 = s2 * c3 + c2 * s3;
        let c23 = c2 * c3 - s2 * s3;
        let s12 = s1 * c2 + c1 * s2;
        let c12 = c1 * c2 - s1 * s2;
        let s123 = s1 * c23 + c1 * s23;
        let c123 = c1 * c23 - s1 * s23;
        Self {
            c_abs: [c1, c12, c123],
            s_abs: [s1, s12, s123],
            c2,
            s2,
            c3,
            s3,
            c23,
            s23,
        }
    }
}

impl Limb3 {
    pub fn new(params: Limb3Params) -> Self {
        let [l1, l2, l3] = params.links;
        let (m1, m2, m3) = (l1.mass_kg, l2.mass_kg, l3.mass_kg);
        let (a1, a2) = (l1.length_m, l2.length_m);
        let (c1, c2, c3) = (l1.com_m, l2.com_m, l3.com_m);
        let (i1, i2, i3) = (l1.inertia_kgm2, l2.inertia_kgm2, l3.inertia_kgm2);
        let a13 = i3 + m3 * c3 * c3;
        let a12 = i2 + m2 * c2 * c2 + m3 * a2 * a2 + a13;
        let a11 = i1 + m1 * c1 * c1 + m2 * a1 * a1 + m3 * a1 * a1 + a12;
        Self {
            params,
            a11,
            a12,
            a13,
            p1: a1 * (m2 * c2 + m3 * a2),
            p2: a1 * m3 * c3,
            p3: a2 * m3 * c3,
            weight_moment: [m1 * c1 + (m2 + m3) * a1, m2 * c2 + m3 * a2, m3 * c3],
        }
    }

    pub fn params(&self) -> &Limb3Params {
        &self.params
    }

    /// Inertia matrix `M(q)`.
    pub fn mass_matrix(&self, q: &Vector3<f64>) -> Matrix3<f64> {
        self.mass_matrix_at(&Pose::new(q))
    }

    /// [`Self::mass_matrix`] at a precomputed pose.
    pub fn mass_matrix_at(&self, t: &Pose) -> Matrix3<f64> {
        let (p1, p2, p3) = (self.p1, self.p2, self.p3);
        let m11 = self.a11 + 2.0 * (p1 * t.c2 + p2 * t.c23 + p3 * t.c3);
        let m12 = self.a12 + p1 * t.c2 + p2 * t.c23 + 2.0 * p3 * t.c3;
        let m13 = self.a13 + p2 * t.c23 + p3 * t.c3;
        let m22 = self.a12 + 2.0 * p3 * t.c3;
        let m23 = self.a13 + p3 * t.c3;
        let m33 = self.a13;
        Matrix3::new(m11, m12, m13, m12, m22, m23, m13, m23, m33)
    }

    /// `dM/dq_k` for k = 0..3; `M` does not depend on `q_1`.
    fn mass_matrix_partials(&self, t: &Pose) -> [Matrix3<f64>; 3] {
        let (p1, p2, p3) = (self.p1, self.p2, self.p3);
        let d2_11 = -2.0 * (p1 * t.s2 + p2 * t.s23);
        let d2_12 = -(p1 * t.s2 + p2 * t.s23);
        let d2_13 = -p2 * t.s23;
        let dq2 = Matrix3::new(d2_11, d2_12, d2_13, d2_12, 0.0, 0.0, d2_13, 0.0, 0.0);
        let d3_11 = -2.0 * (p2 * t.s23 + p3 * t.s3);
        let d3_12 = -(p2 * t.s23) - 2.0 * p3 * t.s3;
        let d3_13 = -(p2 * t.s23 + p3 * t.s3);
        let d3_22 = -2.0 * p3 * t.s3;
        let d3_23 = -p3 * t.s3;
        let dq3 = Matrix3::new(d3_11, d3_12, d3_13, d3_12, d3_22, d3_23, d3_13, d3_23, 0.0);
        [Matrix3::zeros(), dq2, dq3]
    }

    /// Coriolis and centrifugal matrix `C(q, q')` from the Christoffel symbols of `M`:
    /// `C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) q'_i`.
    pub fn coriolis_matrix(&self, q: &Vector3<f64>, qd: &Vector3<f64>) -> Matrix3<f64> {
        let dm = self.mass_matrix_partials(&Pose::new(q));
        let mut c = Matrix3::zeros();
        for k in 0..3 {
            for j in 0..3 {
                let mut sum = 0.0;
                for i in 0..3 {
                    sum += 0.5 * (dm[i][(k, j)] + dm[j][(k, i)] - dm[k][(i, j)]) * qd[i];
                }
                c[(k, j)] = sum;
            }
        }
        c
    }

    /// `C(q, q') q'`.
    pub fn coriolis(&self, q: &Vector3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        self.coriolis_trig(&Pose::new(q), qd)
    }

    fn coriolis_trig(&self, t: &Pose, qd: &Vector3<f64>) -> Vector3<f64> {
        // The Christoffel sum of `coriolis_matrix` multiplied out for this chain (the tests
        // hold the two equal); it runs in every dynamics evaluation.
        let (p1, p2, p3) = (self.p1 * t.s2, self.p2 * t.s23, self.p3 * t.s3);
        let (w1, w2, w3) = (qd[0], qd[1], qd[2]);
        let w12 = w1 + w2;
        let w23 = w2 + w3;
        Vector3::new(
            -p1 * (2.0 * w1 + w2) * w2 - p2 * (2.0 * w1 + w23) * w23 - p3 * (2.0 * w12 + w3) * w3,
            (p1 + p2) * w1 * w1 - p3 * (2.0 * w12 + w3) * w3,
            p2 * w1 * w1 + p3 * w12 * w12,
        )
    }

    /// Gravity vector `G(q) = dV/dq` with `V = -sum m_i g . p_ci`.
    pub fn gravity(&self, q: &Vector3<f64>) -> Vector3<f64> {
        self.gravity_trig(&Pose::new(q))
    }

    fn gravity_trig(&self, t: &Pose) -> Vector3<f64> {
        let [gx, gy] = self.params.gravity_mps2;
        // Each link n contributes -w_n g . u_perp(phi_n) to every joint at or before it.
        let mut per_link = [0.0; 3];
        for (n, out) in per_link.iter_mut().enumerate() {
            let g_dot_perp = -gx * t.s_abs[n] + gy * t.c_abs[n];
            *out = -self.weight_moment[n] * g_dot_perp;
        }
        Vector3::new(
            per_link[0] + per_link[1] + per_link[2],
            per_link[1] + per_link[2],
            per_link[2],
        )
    }

    /// Rigid-body inverse dynamics `M q'' + C q' + G` (no friction, no elasticity).
    pub fn inverse_dynamics(
        &self,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        qdd: &Vector3<f64>,
    ) -> Vector3<f64> {
        let t = Pose::new(q);
        self.mass_matrix_at(&t) * qdd + self.coriolis_trig(&t, qd) + self.gravity_trig(&t)
    }

    /// Joint friction `F(q')` of eqs. (15)-(18), regularised (see [`JointFriction`]).
    pub fn friction(&self, qd: &Vector3<f64>) -> Vector3<f64> {
        let f = &self.params.friction;
        Vector3::new(f[0].torque(qd[0]), f[1].torque(qd[1]), f[2].torque(qd[2]))
    }

    /// Elastic term `K q` of eq. (8).
    pub fn elastic(&self, q: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from(self.params.stiffness_nm_per_rad).component_mul(q)
    }

    /// Forward dynamics: `q''` from eq. (8) with applied joint torques `tau` (drive plus
    /// `J^T F_ext`). Returns `None` only if `M` is not positive definite (bad parameters).
    pub fn forward_dynamics(
        &self,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        tau: &Vector3<f64>,
    ) -> Option<Vector3<f64>> {
        const NO_POINTS: [LinkPoint; 3] = [LinkPoint {
            link: 0,
            distance_m: 0.0,
        }; 3];
        self.forward_dynamics_with_forces(q, qd, tau, &NO_POINTS, &[Vector2::new(0.0, 0.0); 3])
    }

    /// Forward dynamics with external forces `forces[i]` (base frame) at `points[i]`, sharing
    /// one evaluation of the configuration's sines and cosines. Zero forces cost nothing.
    pub fn forward_dynamics_with_forces(
        &self,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        tau: &Vector3<f64>,
        points: &[LinkPoint; 3],
        forces: &[Vector2<f64>; 3],
    ) -> Option<Vector3<f64>> {
        let t = Pose::new(q);
        let rhs = tau + self.torques_from_forces_trig(&t, points, forces)
            - self.coriolis_trig(&t, qd)
            - self.gravity_trig(&t)
            - self.elastic(q)
            - self.friction(qd);
        solve_positive_definite(&self.mass_matrix_at(&t), &rhs)
    }

    /// `sum_i J_i^T f_i` for forces in the base frame at three points.
    pub fn joint_torques_from_forces(
        &self,
        q: &Vector3<f64>,
        points: &[LinkPoint; 3],
        forces: &[Vector2<f64>; 3],
    ) -> Vector3<f64> {
        self.torques_from_forces_trig(&Pose::new(q), points, forces)
    }

    /// `sum_i J_i^T R(phi_i) f_i` for forces given in each point's link frame (x along the
    /// link), as load cells on the links report them.
    pub fn joint_torques_from_link_forces(
        &self,
        q: &Vector3<f64>,
        points: &[LinkPoint; 3],
        forces_in_link: &[[f64; 2]; 3],
    ) -> Vector3<f64> {
        let t = Pose::new(q);
        let mut in_base = [Vector2::zeros(); 3];
        for ((out, point), [fx, fy]) in in_base.iter_mut().zip(points).zip(forces_in_link) {
            let (s, c) = (t.s_abs[point.link.min(2)], t.c_abs[point.link.min(2)]);
            *out = Vector2::new(c * fx - s * fy, s * fx + c * fy);
        }
        self.torques_from_forces_trig(&t, points, &in_base)
    }

    fn torques_from_forces_trig(
        &self,
        t: &Pose,
        points: &[LinkPoint; 3],
        forces: &[Vector2<f64>; 3],
    ) -> Vector3<f64> {
        let mut total = Vector3::zeros();
        for (point, f) in points.iter().zip(forces) {
            if f.x != 0.0 || f.y != 0.0 {
                total += self.point_jacobian_at(t, *point).transpose() * f;
            }
        }
        total
    }

    /// Kinetic energy `1/2 q'^T M q'`.
    pub fn kinetic_energy(&self, q: &Vector3<f64>, qd: &Vector3<f64>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(q) * qd))
    }

    /// Potential energy `-sum m_i g . p_ci` (zero at the base).
    pub fn potential_energy(&self, q: &Vector3<f64>) -> f64 {
        let g = Vector2::from(self.params.gravity_mps2);
        (0..3)
            .map(|i| {
                let link = &self.params.links[i];
                let p = self.point_in_base(
                    q,
                    LinkPoint {
                        link: i,
                        distance_m: link.com_m,
                    },
                );
                -link.mass_kg * g.dot(&p)
            })
            .sum()
    }

    /// Absolute angle of each link in the base frame.
    pub fn link_angles(q: &Vector3<f64>) -> [f64; 3] {
        [q[0], q[0] + q[1], q[0] + q[1] + q[2]]
    }

    /// Forward kinematics of the DH chain: the base, knee, ankle and toe positions.
    pub fn joint_positions(&self, q: &Vector3<f64>) -> [Vector2<f64>; 4] {
        let mut out = [Vector2::zeros(); 4];
        let phi = Self::link_angles(q);
        for i in 0..3 {
            let l = self.params.links[i].length_m;
            out[i + 1] = out[i] + l * Vector2::new(phi[i].cos(), phi[i].sin());
        }
        out
    }

    /// Position of a point on a link, in the base frame.
    pub fn point_in_base(&self, q: &Vector3<f64>, point: LinkPoint) -> Vector2<f64> {
        let phi = Self::link_angles(q);
        let mut p = Vector2::zeros();
        for (n, angle) in phi.iter().enumerate().take(point.link + 1) {
            let arm = self.arm(n, point);
            p += arm * Vector2::new(angle.cos(), angle.sin());
        }
        p
    }

    /// Jacobian of a point on a link: `p' = J q'`. Columns of joints distal to the link are 0.
    pub fn point_jacobian(&self, q: &Vector3<f64>, point: LinkPoint) -> Matrix2x3<f64> {
        self.point_jacobian_at(&Pose::new(q), point)
    }

    /// [`Self::point_jacobian`] at a precomputed pose.
    pub fn point_jacobian_at(&self, t: &Pose, point: LinkPoint) -> Matrix2x3<f64> {
        let last = point.link.min(2);
        let mut jac = Matrix2x3::zeros();
        // Column j sums the perpendiculars of links j..=last, so accumulate from the tip.
        let mut col = Vector2::zeros();
        for n in (0..=last).rev() {
            col += self.arm(n, point) * Vector2::new(-t.s_abs[n], t.c_abs[n]);
            jac.set_column(n, &col);
        }
        jac
    }

    /// `J'(q, q') q'`: the point's acceleration when `q'' = 0`.
    pub fn point_acceleration_bias(
        &self,
        q: &Vector3<f64>,
        qd: &Vector3<f64>,
        point: LinkPoint,
    ) -> Vector2<f64> {
        self.point_acceleration_bias_at(&Pose::new(q), qd, point)
    }

    /// [`Self::point_acceleration_bias`] at a precomputed pose.
    pub fn point_acceleration_bias_at(
        &self,
        t: &Pose,
        qd: &Vector3<f64>,
        point: LinkPoint,
    ) -> Vector2<f64> {
        let phid = [qd[0], qd[0] + qd[1], qd[0] + qd[1] + qd[2]];
        let mut a = Vector2::zeros();
        for n in 0..=point.link.min(2) {
            a -= self.arm(n, point) * phid[n] * phid[n] * Vector2::new(t.c_abs[n], t.s_abs[n]);
        }
        a
    }

    /// Joint torques produced by a force `f` (base frame) acting at a point: `J^T f`.
    pub fn joint_torque_from_force(
        &self,
        q: &Vector3<f64>,
        point: LinkPoint,
        f: &Vector2<f64>,
    ) -> Vector3<f64> {
        self.point_jacobian(q, point).transpose() * f
    }

    /// Lever of link `n` in the position of `point`: the full link length for links before the
    /// point's link, the distance along the link for its own.
    fn arm(&self, n: usize, point: LinkPoint) -> f64 {
        if n == point.link {
            point.distance_m
        } else {
            self.params.links[n].length_m
        }
    }
}

/// Solves `M x = b` for a symmetric 3x3 `M` by its LDL^T factors, or `None` if `M` is not
/// positive definite. Written out because it runs 17 times per simulated tick and the generic
/// decomposition costs four times as much at this size.
fn solve_positive_definite(m: &Matrix3<f64>, b: &Vector3<f64>) -> Option<Vector3<f64>> {
    // NaN pivots must fail too, hence no `<= 0.0`.
    let positive = |x: f64| x > 0.0;
    let d1 = m[(0, 0)];
    if !positive(d1) {
        return None;
    }
    let l21 = m[(1, 0)] / d1;
    let l31 = m[(2, 0)] / d1;
    let d2 = m[(1, 1)] - l21 * l21 * d1;
    if !positive(d2) {
        return None;
    }
    let l32 = (m[(2, 1)] - l31 * l21 * d1) / d2;
    let d3 = m[(2, 2)] - l31 * l31 * d1 - l32 * l32 * d2;
    if !positive(d3) {
        return None;
    }
    // Forward (L y = b), diagonal, backward (L^T x = z).
    let y1 = b[0];
    let y2 = b[1] - l21 * y1;
    let y3 = b[2] - l31 * y1 - l32 * y2;
    let x3 = y3 / d3;
    let x2 = y2 / d2 - l32 * x3;
    let x1 = y1 / d1 - l21 * x2 - l31 * x3;
    Some(Vector3::new(x1, x2, x3))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closed_form_coriolis_equals_the_christoffel_sum() {
        let model = Limb3::new(Limb3Params::default());
        for k in 0..200 {
            let x = f64::from(k);
            let q = Vector3::new(
                (0.7 * x).sin() * 3.0,
                (1.3 * x).cos() * 3.0,
                (0.37 * x).sin() * 3.0,
            );
            let qd = Vector3::new(
                (0.9 * x).cos() * 4.0,
                (0.23 * x).sin() * 4.0,
                (1.7 * x).cos() * 4.0,
            );
            let christoffel = model.coriolis_matrix(&q, &qd) * qd;
            assert!(
                (model.coriolis(&q, &qd) - christoffel).amax() < 1e-12,
                "{q} {qd}"
            );
        }
    }

    #[test]
    fn ldl_solve_matches_nalgebra_and_rejects_indefinite() {
        let m = Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0);
        let b = Vector3::new(1.0, -2.0, 0.5);
        let ours = solve_positive_definite(&m, &b).unwrap();
        let theirs = m.cholesky().unwrap().solve(&b);
        assert!((ours - theirs).amax() < 1e-14);
        let indefinite = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(solve_positive_definite(&indefinite, &b).is_none());
        assert!(solve_positive_definite(&Matrix3::from_element(f64::NAN), &b).is_none());
    }
}
