//! The cart-table model of the lateral plane (sec. 4, eq. 6-10).

use nalgebra::{Matrix3, RowVector3, Vector3};

/// The linear inverted pendulum / cart-table model of eq. 6-10, discretised by zero-order hold.
///
/// State x = \[y, ẏ, ÿ\] (eq. 7): lateral CoM position \[m\], velocity \[m/s\], acceleration
/// \[m/s²\]; input u = the lateral CoM jerk \[m/s³\], held constant over one period `dt`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lipm {
    /// Sample period T \[s\].
    pub dt: f64,
    /// Sole → CoM height h_com of the LIPM \[m\] (not the sagittal ankle → CoM height).
    pub h_com: f64,
    /// Gravity g \[m/s²\].
    pub gravity: f64,
}

impl Lipm {
    /// State matrix A of eq. 9: the exact ZOH transition of a triple integrator over T.
    pub fn a(&self) -> Matrix3<f64> {
        let t = self.dt;
        Matrix3::new(1.0, t, t * t / 2.0, 0.0, 1.0, t, 0.0, 0.0, 1.0)
    }

    /// Input matrix B of eq. 9 = \[T³/6, T²/2, T\]: the response to one period of unit jerk.
    pub fn b(&self) -> Vector3<f64> {
        let t = self.dt;
        Vector3::new(t * t * t / 6.0, t * t / 2.0, t)
    }

    /// ZMP output row C_zmp of eq. 10 = \[1, 0, −h_com/g\]: y_zmp = y − (h_com/g)·ÿ (eq. 6).
    pub fn c(&self) -> RowVector3<f64> {
        RowVector3::new(1.0, 0.0, -self.h_com / self.gravity)
    }

    /// One step of eq. 8: x_{t+1} = A·x_t + B·u_t, u_t the jerk \[m/s³\] held over T.
    pub fn step(&self, x: &Vector3<f64>, jerk: f64) -> Vector3<f64> {
        self.a() * x + self.b() * jerk
    }

    /// ZMP of the state x, C_zmp·x (eq. 10) \[m\].
    pub fn zmp(&self, x: &Vector3<f64>) -> f64 {
        (self.c() * x)[0]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> Lipm {
        Lipm { dt: 0.01, h_com: 0.9, gravity: 9.81 }
    }

    /// Eq. 9-10 entry by entry for T = 0.01 s, h_com = 0.9 m, g = 9.81 m/s².
    #[test]
    fn matrices_of_eq_9_and_10_by_hand() {
        let m = model();
        let a = m.a();
        let expected_a = [[1.0, 0.01, 0.00005], [0.0, 1.0, 0.01], [0.0, 0.0, 1.0]];
        for (r, row) in expected_a.iter().enumerate() {
            for (c, v) in row.iter().enumerate() {
                assert!((a[(r, c)] - v).abs() < 1e-18, "A[{r}][{c}] = {}", a[(r, c)]);
            }
        }
        let b = m.b();
        assert!((b[0] - 1.0e-6 / 6.0).abs() < 1e-20);
        assert!((b[1] - 0.00005).abs() < 1e-18);
        assert!((b[2] - 0.01).abs() < 1e-18);
        let c = m.c();
        assert_eq!(c[0], 1.0);
        assert_eq!(c[1], 0.0);
        assert!((c[2] + 0.9 / 9.81).abs() < 1e-16);
        assert!((c[2] + 0.091_743_119_266_055_05).abs() < 1e-15);
    }

    /// ZOH is exact for a triple integrator: one step under constant jerk j equals the
    /// closed-form polynomial y(T) = y + ẏT + ÿT²/2 + jT³/6, ẏ(T) = ẏ + ÿT + jT²/2, ÿ(T) = ÿ + jT.
    #[test]
    fn zoh_step_is_the_exact_polynomial() {
        let m = model();
        let (y, v, a, j) = (0.03, -0.2, 1.5, 40.0);
        let t: f64 = m.dt;
        let x1 = m.step(&Vector3::new(y, v, a), j);
        let y1 = y + v * t + a * t.powi(2) / 2.0 + j * t.powi(3) / 6.0;
        let v1 = v + a * t + j * t.powi(2) / 2.0;
        let a1 = a + j * t;
        assert!((x1[0] - y1).abs() < 1e-16, "{} vs {y1}", x1[0]);
        assert!((x1[1] - v1).abs() < 1e-16);
        assert!((x1[2] - a1).abs() < 1e-15);
        // Ten steps of T equal one polynomial over 10T: no discretisation drift.
        let mut x = Vector3::new(y, v, a);
        for _ in 0..10 {
            x = m.step(&x, j);
        }
        let tt = 10.0 * t;
        let y10 = y + v * tt + a * tt.powi(2) / 2.0 + j * tt.powi(3) / 6.0;
        assert!((x[0] - y10).abs() < 1e-15, "{} vs {y10}", x[0]);
        // ZMP of eq. 6.
        assert!((m.zmp(&x) - (x[0] - 0.9 / 9.81 * x[2])).abs() < 1e-16);
    }
}
