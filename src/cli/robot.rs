//! `avoid robot spheres`: fit a sphere model to a URDF's collision geometry
//! and write it in cuRobo's YAML format.

use std::path::Path;

use anyhow::{bail, Context, Result};
use avoid_everything::fsutil::write_atomic;
use avoid_everything::robot::fit_spheres::fit_spheres;

pub fn spheres(urdf: &Path, out: &Path, max_error: f64) -> Result<()> {
    let text =
        std::fs::read_to_string(urdf).with_context(|| format!("reading {}", urdf.display()))?;
    let dir = urdf.parent().unwrap_or(Path::new("."));
    let fit = fit_spheres(&text, dir, max_error)?;
    for link in &fit.links {
        println!("{:<24} {:>4} spheres", link.link, link.spheres.len());
    }
    println!(
        "{} spheres; max protrusion {:.5} m measured, {:.5} m bound (max error {max_error} m); {} surface points checked, {} uncovered",
        fit.sphere_count(),
        fit.max_protrusion,
        fit.protrusion_bound,
        fit.coverage_points,
        fit.uncovered_points
    );
    if !fit.holds() {
        bail!(
            "the fit does not hold (worst coverage gap {:.2e} m, protrusion bound {:.5} m): nothing written",
            fit.worst_gap,
            fit.protrusion_bound
        );
    }
    let name = urdf
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let header = format!(
        "# Collision spheres for {name}, fitted to its <collision> geometry by\n\
         # `avoid robot spheres --max-error {max_error}` (src/robot/fit_spheres.rs): the spheres cover\n\
         # every shape's surface and reach at most max_error beyond it.\n\
         # {} spheres; measured max protrusion {:.5} m (bound {:.5} m).\n\
         # max_error: {max_error} m\n",
        fit.sphere_count(),
        fit.max_protrusion,
        fit.protrusion_bound
    );
    write_atomic(out, format!("{header}{}", fit.to_curobo_yaml()).as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}
