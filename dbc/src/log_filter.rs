//! The binaries' log filters (`--log`, `RUST_LOG`), checked before anything starts: comma-
//! separated `level` or `target=level` directives with a known level. A typo such as `warning`
//! is an error, not a filter that silently drops every line (tracing's EnvFilter would read
//! `warning` as a target name). Shared by every binary of the project.

use thiserror::Error;

/// The log levels a filter may name.
pub const LOG_LEVELS: [&str; 6] = ["trace", "debug", "info", "warn", "error", "off"];

/// A log filter that is not one.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
#[error("configuration: {source_name} = {value}: {why}")]
pub struct LogFilterError {
    /// Where it came from (`--log`, `RUST_LOG`).
    pub source_name: &'static str,
    /// The filter, quoted and cut to 64 characters.
    pub value: String,
    /// What is wrong with it.
    pub why: &'static str,
}

/// Check one filter; `source` names where it came from in the error.
pub fn check(source: &'static str, filter: &str) -> Result<(), LogFilterError> {
    let bad = |why: &'static str| LogFilterError {
        source_name: source,
        value: format!("{:?}", filter.chars().take(64).collect::<String>()),
        why,
    };
    if filter.trim().is_empty() {
        return Err(bad(
            "empty log filter; give a level: trace, debug, info, warn, error or off",
        ));
    }
    for directive in filter.split(',') {
        let directive = directive.trim();
        let level = match directive.split_once('=') {
            Some((target, level)) => {
                let ok_target = !target.is_empty()
                    && target
                        .bytes()
                        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b':' || b == b'-');
                if !ok_target {
                    return Err(bad(
                        "a directive is `level` or `target=level` (target: a crate or module path)",
                    ));
                }
                level
            }
            None => directive,
        };
        if !LOG_LEVELS.iter().any(|l| l.eq_ignore_ascii_case(level)) {
            return Err(bad(
                "unknown log level; use trace, debug, info, warn, error or off",
            ));
        }
    }
    Ok(())
}

/// The filter to use: `RUST_LOG` when set and not empty (an empty one is ignored, as if
/// unset), else the `--log` value; either must pass [`check`].
pub fn choose(cli: &str, env: Option<&str>) -> Result<String, LogFilterError> {
    match env {
        Some(e) if !e.trim().is_empty() => {
            check("RUST_LOG", e)?;
            Ok(e.to_owned())
        }
        _ => {
            check("--log", cli)?;
            Ok(cli.to_owned())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_targets_typos_and_empty() {
        assert!(check("--log", "info,plant_vcan=debug").is_ok());
        assert!(check("--log", "warning").is_err());
        assert!(check("--log", "").is_err());
        assert!(check("--log", "=info").is_err());
        assert_eq!(choose("info", Some("")), Ok("info".to_owned()));
        assert_eq!(choose("info", Some("debug")), Ok("debug".to_owned()));
        assert!(choose("info", Some("verbose")).is_err());
    }
}
