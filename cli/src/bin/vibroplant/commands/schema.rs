//! `vibroplant schema`: the wire contract's byte layout.

use clap::Args;

use super::CmdResult;

#[derive(Args, Debug)]
pub struct SchemaArgs {
    /// Service-name prefix the JSON's service names use.
    #[arg(long, default_value = vibroplant_schemas::DEFAULT_PREFIX)]
    prefix: String,
    /// Print the layout as JSON (what `schemas/LAYOUT.md` is generated from).
    #[arg(long)]
    json: bool,
}

/// Prints the layout as Markdown (`schemas/LAYOUT.md`) or, with `--json`, as JSON.
pub fn run(a: SchemaArgs) -> CmdResult {
    if a.json {
        println!("{}", vibroplant_schemas::layout_json(&a.prefix));
    } else {
        print!("{}", vibroplant_schemas::layout_markdown());
    }
    Ok(())
}
