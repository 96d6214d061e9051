//! Loading: parse the user's text with spans, merge it over the built-in defaults, resolve the
//! launch entries' real-time settings, deserialize, validate, and map every error back to a
//! key path and a line/column of the user's text.
//!
//! ```text
//! user text ──parse──> spanned tree ─┐
//!                                    ├─ merge (tables by key, arrays whole) ─> fill launch rt
//! defaults  ──parse──> spanned tree ─┘        │
//!                     (spans shifted past     └─> deserialize (deny_unknown_fields) ─> validate
//!                      the user text)
//! ```
//!
//! Default spans are shifted by `user.len() + 1`, so a span tells which text it points into.

use std::borrow::Cow;
use std::ops::Range;

use serde::Deserialize;
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use crate::error::{ConfigError, Issue, Location};
use crate::Config;

/// The shipped defaults (the single source of default values).
pub(crate) const DEFAULTS_TOML: &str = include_str!("defaults.toml");
/// Origin name of the built-in defaults in messages.
pub(crate) const DEFAULTS_ORIGIN: &str = "<built-in defaults>";

/// One step of a key path.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Seg {
    Key(String),
    Index(usize),
}

fn render(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => {
                s.push('[');
                s.push_str(&i.to_string());
                s.push(']');
            }
        }
    }
    s
}

/// Parses `a.b[2].c` into segments (keys contain no `.` or `[` in this schema).
fn parse_path(path: &str) -> Vec<Seg> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (key, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if !key.is_empty() {
            out.push(Seg::Key(key.to_owned()));
        }
        while let Some(stripped) = rest.strip_prefix('[') {
            let Some(end) = stripped.find(']') else { break };
            if let Ok(i) = stripped[..end].parse() {
                out.push(Seg::Index(i));
            }
            rest = &stripped[end + 1..];
        }
    }
    out
}

fn shift(span: Range<usize>, by: usize) -> Range<usize> {
    span.start + by..span.end + by
}

fn shift_value(v: Spanned<DeValue<'_>>, by: usize) -> Spanned<DeValue<'_>> {
    let span = shift(v.span(), by);
    let mut inner = v.into_inner();
    match &mut inner {
        DeValue::Array(items) => {
            for item in items.iter_mut() {
                let taken = std::mem::replace(item, Spanned::new(0..0, DeValue::Boolean(false)));
                *item = shift_value(taken, by);
            }
        }
        DeValue::Table(t) => *t = shift_table(std::mem::take(t), by),
        _ => {}
    }
    Spanned::new(span, inner)
}

fn shift_table(t: DeTable<'_>, by: usize) -> DeTable<'_> {
    t.into_iter()
        .map(|(k, v)| {
            let ks = shift(k.span(), by);
            (Spanned::new(ks, k.into_inner()), shift_value(v, by))
        })
        .collect()
}

/// Merges `over` into `base`: tables key by key (recursively), everything else replaced.
fn merge<'a>(base: &mut DeTable<'a>, over: DeTable<'a>) {
    for (k, v) in over {
        let both_tables = matches!(
            (base.get(&k).map(Spanned::get_ref), v.get_ref()),
            (Some(DeValue::Table(_)), DeValue::Table(_))
        );
        if both_tables {
            if let (Some(DeValue::Table(b)), DeValue::Table(o)) =
                (base.get_mut(&k).map(Spanned::get_mut), v.into_inner())
            {
                merge(b, o);
            }
        } else {
            // Remove first so the key keeps the user's span.
            base.remove(&k);
            base.insert(k, v);
        }
    }
}

fn key(s: &'static str) -> Spanned<Cow<'static, str>> {
    Spanned::new(0..0, Cow::Borrowed(s))
}

fn table<'t, 'a>(t: &'t DeTable<'a>, k: &str) -> Option<&'t DeTable<'a>> {
    match t.get(k)?.get_ref() {
        DeValue::Table(t) => Some(t),
        _ => None,
    }
}

/// Gives each launch entry without its own `rt` table a copy of `rt.process.<name>`.
fn fill_launch_rt(merged: &mut DeTable<'_>) {
    let Some(by_name) = table(merged, "rt")
        .and_then(|rt| table(rt, "process"))
        .cloned()
    else {
        return;
    };
    let Some(DeValue::Table(launch)) = merged.get_mut("launch").map(Spanned::get_mut) else {
        return;
    };
    let Some(DeValue::Array(entries)) = launch.get_mut("processes").map(Spanned::get_mut) else {
        return;
    };
    for entry in entries.iter_mut() {
        let DeValue::Table(t) = entry.get_mut() else {
            continue;
        };
        if t.contains_key("rt") {
            continue;
        }
        let name = match t.get("name").map(Spanned::get_ref) {
            Some(DeValue::String(n)) => n.clone(),
            _ => continue,
        };
        if let Some(rt) = by_name.get(name.as_ref()) {
            t.insert(key("rt"), rt.clone());
        }
    }
}

/// Walks the tree and remembers the innermost key or value whose span holds `target`.
fn find_innermost(
    t: &DeTable<'_>,
    target: &Range<usize>,
    path: &mut Vec<Seg>,
    best: &mut Option<(usize, Vec<Seg>)>,
) {
    for (k, v) in t.iter() {
        path.push(Seg::Key(k.get_ref().to_string()));
        consider(k.span(), target, path, best);
        consider(v.span(), target, path, best);
        find_in_value(v.get_ref(), target, path, best);
        path.pop();
    }
}

fn find_in_value(
    v: &DeValue<'_>,
    target: &Range<usize>,
    path: &mut Vec<Seg>,
    best: &mut Option<(usize, Vec<Seg>)>,
) {
    match v {
        DeValue::Table(t) => find_innermost(t, target, path, best),
        DeValue::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                path.push(Seg::Index(i));
                consider(item.span(), target, path, best);
                find_in_value(item.get_ref(), target, path, best);
                path.pop();
            }
        }
        _ => {}
    }
}

fn consider(
    span: Range<usize>,
    target: &Range<usize>,
    path: &[Seg],
    best: &mut Option<(usize, Vec<Seg>)>,
) {
    if span.start <= target.start && target.end <= span.end && span.start < span.end {
        let len = span.end - span.start;
        if best.as_ref().is_none_or(|(l, _)| len <= *l) {
            *best = Some((len, path.to_vec()));
        }
    }
}

/// Span of the value at `path` in the tree, if the tree states it.
fn locate(t: &DeTable<'_>, path: &[Seg]) -> Option<Range<usize>> {
    let (first, rest) = path.split_first()?;
    let Seg::Key(k) = first else { return None };
    let mut cur = t.get(k.as_str())?;
    for seg in rest {
        cur = match (seg, cur.get_ref()) {
            (Seg::Key(k), DeValue::Table(t)) => t.get(k.as_str())?,
            (Seg::Index(i), DeValue::Array(a)) => a.get(*i)?,
            _ => return None,
        };
    }
    Some(cur.span())
}

fn syntax_error(text: &str, origin: &str, e: &toml::de::Error) -> ConfigError {
    let message = e.message().trim_end().to_owned();
    // The parser says only "duplicate key" and where: name the key (with its table).
    let key = e
        .span()
        .filter(|_| message.starts_with("duplicate key"))
        .and_then(|s| key_at(text, s));
    let message = match &key {
        Some(k) => format!("duplicate key `{k}`: it is stated twice"),
        None => message,
    };
    ConfigError::Parse {
        origin: origin.to_owned(),
        key,
        location: e.span().map(|s| Location::of_offset(text, s.start)),
        message,
    }
}

/// The key written at `span` of `text`, prefixed with the table header it is under
/// (`[teleop]` then `port` is `teleop.port`; an array of tables' index is not counted).
fn key_at(text: &str, span: Range<usize>) -> Option<String> {
    let name = text.get(span.clone())?.trim();
    let name = name.trim_matches(|c| c == '"' || c == '\'' || c == '[' || c == ']');
    if name.is_empty() {
        return None;
    }
    let before = text.get(..span.start)?;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    // A duplicated table header names itself.
    if text[line_start..].trim_start().starts_with('[') {
        return Some(name.to_owned());
    }
    let table = before[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.starts_with('['))
        .map(|l| {
            l.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_owned()
        })
        .filter(|t| !t.is_empty());
    Some(match table {
        Some(t) => format!("{t}.{name}"),
        None => name.to_owned(),
    })
}

/// Arrays of a fixed length in the schema that the user states with more entries: serde
/// reads a `[T; N]` from the first N entries and would ignore the rest without a word.
fn too_long_arrays(user: &DeTable<'_>, text: &str, origin: &str) -> Result<(), ConfigError> {
    let err =
        |path: &[Seg], items: &[Spanned<DeValue<'_>>], n: usize, what: &str| ConfigError::Parse {
            origin: origin.to_owned(),
            key: Some(render(path)),
            location: Some(Location::of_offset(text, items[n].span().start)),
            message: format!("{} entries, but {what}", items.len()),
        };
    let Some(robot) = table(user, "robot") else {
        return Ok(());
    };
    let Some(DeValue::Array(legs)) = robot.get("legs").map(Spanned::get_ref) else {
        return Ok(());
    };
    let mut path = vec![Seg::Key("robot".into()), Seg::Key("legs".into())];
    if legs.len() > shm_types::LEGS {
        let what = format!("the robot has exactly {} legs", shm_types::LEGS);
        return Err(err(&path, legs, shm_types::LEGS, &what));
    }
    for (i, leg) in legs.iter().enumerate() {
        let DeValue::Table(t) = leg.get_ref() else {
            continue;
        };
        let Some(DeValue::Array(joints)) = t.get("joints").map(Spanned::get_ref) else {
            continue;
        };
        if joints.len() > shm_types::JOINTS_PER_LEG {
            path.extend([Seg::Index(i), Seg::Key("joints".into())]);
            let what = format!("a leg has exactly {} joints", shm_types::JOINTS_PER_LEG);
            return Err(err(&path, joints, shm_types::JOINTS_PER_LEG, &what));
        }
    }
    Ok(())
}

/// Parses, merges, deserializes and validates `text`.
pub(crate) fn from_text(text: &str, origin: &str) -> Result<Config, ConfigError> {
    from_text_checked(text, origin, &[])
}

/// [`from_text`], then, when the configuration is valid, the processes' own start-time
/// checks (`checks`); their issues get locations as the validation's do.
pub(crate) fn from_text_checked(
    text: &str,
    origin: &str,
    checks: &[crate::ProcessCheck],
) -> Result<Config, ConfigError> {
    let user = DeTable::parse(text).map_err(|e| syntax_error(text, origin, &e))?;
    let user = user.into_inner();
    too_long_arrays(&user, text, origin)?;
    let defaults = DeTable::parse(DEFAULTS_TOML)
        .map_err(|e| syntax_error(DEFAULTS_TOML, DEFAULTS_ORIGIN, &e))?;
    let base = text.len() + 1;
    let mut merged = shift_table(defaults.into_inner(), base);
    merge(&mut merged, user.clone());
    fill_launch_rt(&mut merged);

    let de = toml::de::Deserializer::from(Spanned::new(0..0, merged));
    let config = Config::deserialize(de).map_err(|e| {
        let message = e.message().trim_end().to_owned();
        match e.span() {
            Some(s) if s.start >= base => {
                let s = s.start - base..s.end - base;
                ConfigError::Parse {
                    origin: DEFAULTS_ORIGIN.to_owned(),
                    key: None,
                    location: Some(Location::of_offset(DEFAULTS_TOML, s.start)),
                    message,
                }
            }
            Some(s) => {
                let mut best = None;
                find_innermost(&user, &s, &mut Vec::new(), &mut best);
                ConfigError::Parse {
                    origin: origin.to_owned(),
                    key: best.map(|(_, p)| render(&p)).filter(|k| !k.is_empty()),
                    location: Some(Location::of_offset(text, s.start)),
                    message,
                }
            }
            None => ConfigError::Parse {
                origin: origin.to_owned(),
                key: None,
                location: None,
                message,
            },
        }
    })?;

    let mut issues = config.issues();
    if issues.is_empty() {
        // A process refuses only what passed the validation; its check may assume that.
        for check in checks {
            issues.extend(check(&config));
        }
    }
    if issues.is_empty() {
        return Ok(config);
    }
    for issue in &mut issues {
        issue.location =
            locate(&user, &parse_path(&issue.key)).map(|s| Location::of_offset(text, s.start));
    }
    Err(ConfigError::Invalid {
        origin: origin.to_owned(),
        issues,
    })
}

/// Attaches nothing: for validation of a `Config` built in code.
pub(crate) fn invalid(origin: &str, issues: Vec<Issue>) -> Result<(), ConfigError> {
    if issues.is_empty() {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            origin: origin.to_owned(),
            issues,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_render_and_parse_back() {
        let p = vec![
            Seg::Key("robot".into()),
            Seg::Key("legs".into()),
            Seg::Index(2),
            Seg::Key("joints".into()),
            Seg::Index(4),
            Seg::Key("min_deg".into()),
        ];
        let s = render(&p);
        assert_eq!(s, "robot.legs[2].joints[4].min_deg");
        assert_eq!(parse_path(&s), p);
        assert_eq!(parse_path("rt.process.servo-sim.cpus[0]").len(), 5);
    }

    #[test]
    fn locate_finds_user_values() {
        let text = "[bus]\nbaud = 9600\n[robot]\nleg = { d1 = 0.5 }\n";
        let t = DeTable::parse(text).unwrap().into_inner();
        let s = locate(&t, &parse_path("bus.baud")).unwrap();
        assert_eq!(&text[s.clone()], "9600");
        assert_eq!(
            Location::of_offset(text, s.start),
            Location { line: 2, column: 8 }
        );
        let s = locate(&t, &parse_path("robot.leg.d1")).unwrap();
        assert_eq!(&text[s], "0.5");
        assert!(locate(&t, &parse_path("gait.period_s")).is_none());
    }
}
