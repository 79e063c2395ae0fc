//! The shape of the source tree (README, Layout): the layers of `src/lib.rs` hold, and
//! the heavy front-end crates stay in their one module.

use crate::common;
use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The code of a file without its unit tests and comments (tests may use any module).
fn code_of(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let code = text.split("#[cfg(test)]").next().unwrap_or("");
    code.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The identifiers after each `prefix` in `code` (`crate::` -> `scene`, `viz`, ...).
fn names_after<'a>(code: &'a str, prefix: &str) -> Vec<&'a str> {
    code.match_indices(prefix)
        .map(|(i, _)| {
            let rest = &code[i + prefix.len()..];
            let end = rest
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(rest.len());
            &rest[..end]
        })
        .collect()
}

/// `src/<top>/...` -> `top` (a file at the root: its stem).
fn top_module(src: &Path, file: &Path) -> String {
    let rel = file.strip_prefix(src).unwrap();
    let first = rel
        .components()
        .next()
        .unwrap()
        .as_os_str()
        .to_string_lossy();
    first.trim_end_matches(".rs").to_string()
}

/// One source file of `src/`.
struct Source {
    path: PathBuf,
    /// Its part of the crate: the first component under `src/` (`viz`, `cli`, `main`, ...).
    top: String,
    /// Its code without unit tests and comments ([`code_of`]).
    code: String,
}

/// Every `.rs` file under `src/`.
fn sources() -> Vec<Source> {
    let src = common::repo().join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files
        .into_iter()
        .map(|path| Source {
            top: top_module(&src, &path),
            code: code_of(&path),
            path,
        })
        .collect()
}

#[test]
fn no_module_uses_one_listed_below_it_in_lib_rs() {
    let src = common::repo().join("src");
    let lib = std::fs::read_to_string(src.join("lib.rs")).unwrap();
    let order: Vec<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
        .collect();
    assert!(order.len() > 10, "lib.rs lists its modules as `pub mod x;`");
    let rank = |m: &str| order.iter().position(|o| *o == m);
    let mut upward = Vec::new();
    for f in sources() {
        let Some(mine) = rank(&f.top) else { continue }; // lib.rs, main.rs, cli/
        for dep in names_after(&f.code, "crate::") {
            if let Some(theirs) = rank(dep).filter(|&r| r > mine) {
                upward.push(format!(
                    "{}: `{}` (layer {mine}) uses `{dep}` (layer {theirs})",
                    f.path.display(),
                    f.top
                ));
            }
        }
    }
    upward.sort();
    upward.dedup();
    assert!(
        upward.is_empty(),
        "imports from a lower layer to a higher one (move the shared piece down):\n{}",
        upward.join("\n")
    );
}

#[test]
fn rerun_only_in_viz_and_clap_and_indicatif_only_in_the_binary() {
    let mut wrong = Vec::new();
    for f in sources() {
        let (top, code) = (f.top.as_str(), &f.code);
        let path = &f.path;
        let uses = |krate: &str| {
            code.contains(&format!("{krate}::")) || code.contains(&format!("use {krate}"))
        };
        for krate in ["re_sdk", "re_sdk_types"] {
            if uses(krate) && top != "viz" {
                wrong.push(format!("{} uses {krate} (only viz/ may)", path.display()));
            }
        }
        for krate in ["clap", "indicatif"] {
            if uses(krate) && top != "cli" && top != "main" {
                wrong.push(format!(
                    "{} uses {krate} (only the binary may)",
                    path.display()
                ));
            }
        }
        if top != "cli" && top != "main" && uses("anyhow") {
            wrong.push(format!(
                "{} uses anyhow (library errors are typed)",
                path.display()
            ));
        }
    }
    assert!(wrong.is_empty(), "{}", wrong.join("\n"));
}

#[test]
fn library_errors_are_typed_not_strings() {
    let mut found = Vec::new();
    for f in sources() {
        for (n, line) in f.code.lines().enumerate() {
            let squeezed: String = line.split_whitespace().collect();
            if (squeezed.contains(",String>{") && squeezed.contains("Result<"))
                || squeezed.contains("typeErr=String")
                || squeezed.contains("typeError=String")
            {
                found.push(format!("{}:{}: {}", f.path.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "Result<_, String> in library code:\n{}",
        found.join("\n")
    );
}

#[test]
fn main_rs_only_parses_and_dispatches() {
    let main = std::fs::read_to_string(common::repo().join("src/main.rs")).unwrap();
    assert!(
        main.lines().count() < 60,
        "src/main.rs grew: put a command's work in src/cli/"
    );
    assert!(main.contains("mod cli;"));
}
