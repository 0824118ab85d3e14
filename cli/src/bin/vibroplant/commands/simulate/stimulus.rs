//! `simulate --stimulus`: the identification stimuli (chirp, step, multisine).

use clap::Args;
use vibroplant_plant::{Stimulus, Sweep};

/// `simulate --stimulus`: chirp, step or multisine instead of (or, with
/// `excitation.source = sum`, on top of) the internal sine.
#[derive(Args, Debug)]
pub struct StimulusArgs {
    /// Identification stimulus (excitation.source internal becomes external).
    #[arg(long, value_name = "KIND", value_parser = ["chirp", "step", "multisine"], conflicts_with = "force_from")]
    pub stimulus: Option<String>,
    /// Stimulus amplitude (chirp, multisine: total) or step level, N [default: excitation.amplitude_n].
    #[arg(
        long,
        value_name = "N",
        allow_negative_numbers = true,
        requires = "stimulus"
    )]
    stimulus_n: Option<f64>,
    /// Chirp start / multisine lowest frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 30.0, requires = "stimulus")]
    from_hz: f64,
    /// Chirp end / multisine highest frequency, Hz.
    #[arg(long, value_name = "HZ", default_value_t = 70.0, requires = "stimulus")]
    to_hz: f64,
    /// Chirp sweep law.
    #[arg(long, value_parser = ["log", "linear"], default_value = "log", requires = "stimulus")]
    sweep: String,
    /// Chirp / multisine duration, s [default: the run's --duration]; zero force after.
    #[arg(long, value_name = "S", requires = "stimulus")]
    stimulus_s: Option<f64>,
    /// Step time, s.
    #[arg(long, value_name = "S", default_value_t = 0.0, requires = "stimulus")]
    step_at_s: f64,
    /// Multisine: number of equally spaced lines from --from-hz to --to-hz.
    #[arg(long, value_name = "N", default_value_t = 10, requires = "stimulus")]
    lines: usize,
}

impl StimulusArgs {
    pub fn stimulus(&self, default_n: f64, run_s: f64) -> Result<Option<Stimulus>, String> {
        let Some(kind) = &self.stimulus else {
            return Ok(None);
        };
        let amplitude_n = self.stimulus_n.unwrap_or(default_n);
        let duration_s = self.stimulus_s.unwrap_or(run_s);
        let stimulus = match kind.as_str() {
            "chirp" => Stimulus::Chirp {
                amplitude_n,
                from_hz: self.from_hz,
                to_hz: self.to_hz,
                duration_s,
                sweep: if self.sweep == "linear" {
                    Sweep::Linear
                } else {
                    Sweep::Log
                },
            },
            "step" => Stimulus::Step {
                level_n: amplitude_n,
                at_s: self.step_at_s,
            },
            _ => {
                let n = self.lines.max(1);
                let frequencies_hz = (0..n)
                    .map(|i| {
                        if n == 1 {
                            self.from_hz
                        } else {
                            self.from_hz + (self.to_hz - self.from_hz) * i as f64 / (n - 1) as f64
                        }
                    })
                    .collect();
                Stimulus::Multisine {
                    amplitude_n,
                    frequencies_hz,
                    duration_s,
                }
            }
        };
        stimulus
            .validate()
            .map_err(|e| format!("--stimulus {kind}: {e}"))?;
        Ok(Some(stimulus))
    }
}
