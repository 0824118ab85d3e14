//! `schemas/LAYOUT.md` carries exactly the text of `layout_markdown()`
//! between its markers. Regenerate it with
//!
//! ```sh
//! VIBROPLANT_BLESS=1 cargo test -p vibroplant-schemas --test schemas layout_md
//! ```

use std::path::Path;

const BEGIN: &str = "<!-- BEGIN GENERATED: layout_markdown(), do not edit by hand -->";
const END: &str = "<!-- END GENERATED -->";

#[test]
fn layout_md_matches_layout_markdown() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("LAYOUT.md");
    let text = std::fs::read_to_string(&path).expect("schemas/LAYOUT.md is readable");
    let (head, rest) = text
        .split_once(BEGIN)
        .unwrap_or_else(|| panic!("LAYOUT.md lacks the line {BEGIN}"));
    let (body, tail) = rest
        .split_once(END)
        .unwrap_or_else(|| panic!("LAYOUT.md lacks the line {END}"));
    let want = format!("\n{}\n", vibroplant_schemas::layout_markdown());
    if body == want {
        return;
    }
    if std::env::var_os("VIBROPLANT_BLESS").is_some_and(|v| v == "1") {
        std::fs::write(&path, format!("{head}{BEGIN}{want}{END}{tail}"))
            .expect("schemas/LAYOUT.md is writable");
        eprintln!("rewrote {}", path.display());
        return;
    }
    panic!(
        "schemas/LAYOUT.md is out of date with layout_markdown().\n\
         Regenerate it with:\n\n    \
         VIBROPLANT_BLESS=1 cargo test -p vibroplant-schemas --test schemas layout_md\n\n\
         then review and commit the diff (bump SCHEMA_VERSION if the wire layout changed)."
    );
}
