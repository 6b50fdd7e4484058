//! The binaries' log filters (`--log`, `RUST_LOG`), checked before anything starts: comma-
//! separated `level` or `target=level` directives with a known level. A typo such as `warning`
//! is an error, not a filter that silently drops every line (tracing's EnvFilter would read
//! `warning` as a target name). Levels are taken in any case (`INFO` = `info`), as tracing
//! reads them; targets are case-sensitive. Shared by every binary of the project, with its
//! `--help` text [`LOG_HELP`].

use thiserror::Error;

/// The log levels a filter may name.
pub const LOG_LEVELS: [&str; 6] = ["trace", "debug", "info", "warn", "error", "off"];

/// The `--log` option's help, the same in every binary (`#[arg(help = LOG_HELP)]`).
pub const LOG_HELP: &str = "Log filter on stderr: a level, or comma-separated level and \
    target=level directives (e.g. info, or info,gateway=debug). Levels: trace, debug, info, \
    warn, error, off, in any case (INFO = info). RUST_LOG overrides it when set; an unknown \
    level is an error";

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

    /// Levels in any case, as the help says and tracing reads them (issue 26 item 5).
    #[test]
    fn levels_in_any_case_are_the_same_level() {
        for level in LOG_LEVELS {
            let upper = level.to_ascii_uppercase();
            let title = format!("{}{}", &upper[..1], &level[1..]);
            for v in [level.to_string(), upper, title] {
                assert!(check("--log", &v).is_ok(), "{v}");
                assert!(check("--log", &format!("gateway={v}")).is_ok(), "{v}");
            }
        }
        assert!(check("--log", "Infoo").is_err());
        assert!(LOG_HELP.contains("in any case"));
    }
}
