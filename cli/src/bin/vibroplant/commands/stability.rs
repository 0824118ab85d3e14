//! What `serve` and `simulate` will say of a plant's stability, told by the offline
//! commands before they print: a free armature drifts, an electromagnet exciter may be
//! refused (docs/exciter.md).

use vibroplant_plant::analysis::FREE_ARMATURE_WARNING;
use vibroplant_server::config::Config;

/// Warns of a free armature (`plant.c2 = 0`), or tells an electromagnet plant's verdict.
pub fn warn_free_armature(config: &Config) {
    if config.exciter.is_electromagnet() {
        warn_exciter(config);
    } else if config.plant.armature_is_free() {
        eprintln!("warning: {FREE_ARMATURE_WARNING}");
    }
}

/// An electromagnet plant's stability, as `serve` and `simulate` will judge it: the
/// static margin of `plant.c2` over the magnets' negative stiffness and the start of
/// the built-in supply from rest (docs/exciter.md).
fn warn_exciter(config: &Config) {
    let op = vibroplant_plant::exciter::operating_point(
        &config.exciter,
        &config.plant,
        config.excitation.omega_rad_s,
    );
    match exciter_verdict(config) {
        Ok(()) => eprintln!(
            "exciter: stable: the magnets' negative stiffness is {:.3e} N/m, plant.c2 outweighs it {:.2}-fold (>= {}), and the armature survives the built-in supply switching on from rest",
            op.negative_stiffness_n_m,
            op.stiffness_margin,
            vibroplant_plant::exciter::MIN_STIFFNESS_MARGIN
        ),
        Err(e) => eprintln!("warning: exciter: unstable, serve and simulate refuse it: {e}"),
    }
}

/// What `serve` and `simulate` will say of this exciter: the static margin and the
/// start from rest (`Stepper::from_config`), as an electromagnet plant.
pub fn exciter_verdict(config: &Config) -> Result<(), String> {
    let mut physics = config.physics();
    physics.exciter.kind = vibroplant_plant::ExciterKind::Electromagnet;
    vibroplant_plant::Stepper::from_config(&physics)
        .map(|_| ())
        .map_err(|e| e.to_string())
}
