use nalgebra::Vector6;
use vibroplant_server::model::{Model, PlantState};
use vibroplant_server::params::PlantParams;
use vibroplant_server::stepper::{Integrator, Stepper};
fn main() {
    let p = PlantParams { c2: 1500.0, ..Default::default() };
    let model = Model::new(&p);
    let mut state = PlantState::new(0, Vector6::new(1e-3, -2e-3, 0.5e-3, 0.1, -0.05, 0.2));
    let t0 = std::time::Instant::now();
    let e0 = model.energy(&state.x(), &state.v());
    let mut s = Stepper::new(&p, 1e-4, Integrator::Exact, None).unwrap();
    for k in 1..=1_000_000u64 {
        s.step(&mut state, 0.0);
        if k.is_power_of_two() || k % 100000 == 0 {
            let e = model.energy(&state.x(), &state.v());
            println!("{k} {:e}", (e - e0) / e0);
        }
    }
    println!("{:?}", t0.elapsed());
}
