//! `vibroplant plot RUN.csv`: a recording (`serve --record`) or a `simulate --csv` run
//! as panels.

use clap::Args;
use std::path::PathBuf;
use vibroplant_server::{plot, serve};

use super::CmdResult;

#[derive(Args, Debug)]
pub struct PlotArgs {
    /// The run's CSV (header tick,t_s,x1_m,x2_m,x3_m,...,force_n[,flags]).
    #[arg(value_name = "RUN.csv")]
    csv: PathBuf,
    /// Where to write the SVG [default: RUN.svg beside the CSV].
    #[arg(long, value_name = "FILE.svg")]
    out: Option<PathBuf>,
}

/// `vibroplant plot RUN.csv`: the panels of any recording or simulate CSV.
pub fn run(a: PlotArgs) -> CmdResult {
    let PlotArgs { csv, out } = a;
    let csv = csv.as_path();
    let text = std::fs::read_to_string(csv).map_err(|e| format!("{}: {e}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| format!("{}: empty file", csv.display()))?
        .split(',')
        .collect();
    let column = |name: &str| header.iter().position(|h| *h == name);
    let need = |name: &str| {
        column(name).ok_or_else(|| {
            format!(
                "{}: no column {name} (header: {}; expected the simulate --csv / serve --record header)",
                csv.display(),
                header.join(",")
            )
        })
    };
    let (ct, cx1, cx2, cx3, cf) = (
        need("t_s")?,
        need("x1_m")?,
        need("x2_m")?,
        need("x3_m")?,
        need("force_n")?,
    );
    let cflags = column("flags");
    let (mut t, mut x, mut f, mut flags) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (i, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != header.len() {
            // A recording cut by a crash ends on a partial line: plot what is whole.
            eprintln!(
                "vibroplant plot: {}: line {} is incomplete; plotting the rows before it",
                csv.display(),
                i + 2
            );
            break;
        }
        let num = |c: usize| -> Result<f64, String> {
            fields[c]
                .parse()
                .map_err(|e| format!("{}: line {}: {}: {e}", csv.display(), i + 2, header[c]))
        };
        t.push(num(ct)?);
        x.push([num(cx1)?, num(cx2)?, num(cx3)?]);
        f.push(num(cf)?);
        if let Some(c) = cflags {
            flags.push(
                fields[c]
                    .parse::<u32>()
                    .map_err(|e| format!("{}: line {}: flags: {e}", csv.display(), i + 2))?,
            );
        }
    }
    let out = out.unwrap_or_else(|| csv.with_extension("svg"));
    let meta = serve::meta_path(csv);
    let mut title = format!(
        "{}: {} ticks, t = {:.3} to {:.3} s",
        csv.file_name().map_or_else(
            || csv.display().to_string(),
            |n| n.to_string_lossy().into_owned()
        ),
        t.len(),
        t.first().copied().unwrap_or(0.0),
        t.last().copied().unwrap_or(0.0)
    );
    if meta.exists() {
        title += " (configuration in its .meta.toml)";
    }
    plot::panels_svg(
        &out,
        &title,
        &t,
        &x,
        Some(&f),
        cflags.map(|_| flags.as_slice()),
    )
    .map_err(|e| e.to_string())?;
    eprintln!("vibroplant plot: {}", out.display());
    Ok(())
}
