//! The paper's scenarios (`scenarios/paper/`), built into the binary so that `fleet up`,
//! `fleet reproduce` and `fleet chaos sweep` run from any directory; a `--scenarios DIR` or
//! `--scenario FILE` given on the command line is read from disk instead.

use anyhow::{Context, Result};
use formation_core::scenario::ScenarioFile;
use std::path::Path;

macro_rules! paper {
    ($($name:literal),* $(,)?) => {
        [$(($name, include_str!(concat!("../../scenarios/paper/", $name, ".toml")))),*]
    };
}

/// Every paper scenario: (name, TOML text).
pub const SCENARIOS: [(&str, &str); 10] = paper!(
    "h1-g1-ft",
    "h1-g1-nft",
    "h2-g1-ft",
    "h2-g1-nft",
    "h3-g1-ft",
    "h3-g1-nft",
    "h4-g1-ft",
    "h4-g2-ft",
    "h4-g2-b1",
    "h4-g2-b2",
);

/// The built-in text of paper scenario `name` (e.g. `h4-g2-b2`).
pub fn text(name: &str) -> Option<&'static str> {
    SCENARIOS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Paper scenario `name`: `DIR/name.toml` when a directory is given, else the built-in copy.
/// Returns the file and how to name it in messages.
pub fn read(dir: Option<&Path>, name: &str) -> Result<(ScenarioFile, String)> {
    match dir {
        Some(d) => {
            let path = d.join(format!("{name}.toml"));
            Ok((crate::sim::read_file(&path)?, path.display().to_string()))
        }
        None => {
            let shown = format!("the built-in paper scenario {name}");
            let text = text(name).with_context(|| format!("{name} is not a paper scenario"))?;
            Ok((ScenarioFile::parse(text).with_context(|| shown.clone())?, shown))
        }
    }
}

/// A scenario file given on the command line, or the built-in paper scenario `default`.
pub fn file_or(path: Option<&Path>, default: &str) -> Result<(ScenarioFile, String)> {
    match path {
        Some(p) => Ok((crate::sim::read_file(p)?, p.display().to_string())),
        None => read(None, default),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_paper_scenario_on_disk_is_built_in_and_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper");
        let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok()?.file_name().to_str()?.strip_suffix(".toml").map(String::from))
            .collect();
        on_disk.sort();
        let mut built: Vec<String> = SCENARIOS.iter().map(|(n, _)| n.to_string()).collect();
        built.sort();
        assert_eq!(on_disk, built);
        for (name, _) in SCENARIOS {
            let (f, _) = read(None, name).unwrap();
            formation_core::scenario::validate(f).unwrap();
        }
        assert!(read(None, "h9").is_err());
    }
}
