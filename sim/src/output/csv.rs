//! trajectory.csv: one row per recorded time: t, then per robot i: q1_i, q2_i, dq1_i, dq2_i,
//! tau1_i, tau2_i, theta_hat_norm_i (rad, rad/s, N·m), then formation_error (rad, under the
//! graph and gauge in force; last, so the robot columns keep their places). The final row
//! (t = T) has empty torques.

use crate::Recording;
use anyhow::{Context, Result};
use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes the recording as CSV.
pub fn write_trajectory(path: &Path, rec: &Recording) -> Result<()> {
    let f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = BufWriter::new(f);
    rows(&mut w, rec).and_then(|()| w.flush()).with_context(|| format!("writing {}", path.display()))
}

fn rows(w: &mut impl Write, rec: &Recording) -> std::io::Result<()> {
    write!(w, "t")?;
    for i in 1..=rec.n {
        write!(w, ",q1_{i},q2_{i},dq1_{i},dq2_{i},tau1_{i},tau2_{i},theta_hat_norm_{i}")?;
    }
    writeln!(w, ",formation_error")?;
    for (k, t) in rec.times.iter().enumerate() {
        write!(w, "{t}")?;
        for i in 0..rec.n {
            let r = rec.at(k, i);
            write!(w, ",{},{},{},{}", r.q[0], r.q[1], r.dq[0], r.dq[1])?;
            if r.tau[0].is_finite() {
                write!(w, ",{},{}", r.tau[0], r.tau[1])?;
            } else {
                write!(w, ",,")?;
            }
            write!(w, ",{}", r.theta_hat_norm)?;
        }
        writeln!(w, ",{}", rec.formation_error[k])?;
    }
    Ok(())
}
