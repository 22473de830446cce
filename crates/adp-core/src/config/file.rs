//! Reading a config: a file of at most [`MAX_CONFIG_BYTES`] (a log or `/dev/zero` given
//! by mistake is refused before it fills memory), JSON that repeats no key, TOML as JSON
//! (saying which key holds a value JSON cannot), then the project's or the reference's
//! format.

use serde::Deserialize;
use serde_json::{Map, Value};

use super::reference::is_reference;
use super::settings::Config;
use crate::error::brief;
use crate::{Error, Result};

/// The largest config file read (bytes): a config is a few hundred bytes; anything much
/// larger (`/dev/zero`, a log given by mistake) is refused before it fills memory.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// Reads a config file of at most [`MAX_CONFIG_BYTES`] as UTF-8 text. A named pipe
/// (`--config <(…)`) is read as it comes, but never waited on to be opened: with no
/// writer, it holds nothing, and saying so beats a process that hangs in `open()`.
fn read_capped(path: &std::path::Path) -> Result<String> {
    use std::io::Read;
    let shown = brief(&path.display().to_string());
    let fail = |e: &dyn std::fmt::Display| Error::Config(format!("{shown}: {e}"));
    let file = open_without_waiting(path).map_err(|e| fail(&e))?;
    let regular = file.metadata().is_ok_and(|m| m.is_file());
    let mut bytes = Vec::new();
    file.take(MAX_CONFIG_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(&e))?;
    if bytes.is_empty() && !regular {
        return Err(fail(
            &"nothing to read (a named pipe or device that no one writes to)",
        ));
    }
    if bytes.len() as u64 > MAX_CONFIG_BYTES {
        return Err(fail(&format!(
            "larger than {} KiB: not a config file",
            MAX_CONFIG_BYTES >> 10
        )));
    }
    String::from_utf8(bytes).map_err(|_| fail(&"not UTF-8 text"))
}

/// Opens `path` for reading without waiting for a named pipe's writer, then reads it as
/// usual (blocking: a writer that is there is waited for).
fn open_without_waiting(path: &std::path::Path) -> std::io::Result<std::fs::File> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(rustix::fs::OFlags::NONBLOCK.bits() as i32);
    }
    let file = options.open(path)?;
    #[cfg(unix)]
    {
        let flags = rustix::fs::fcntl_getfl(&file)?;
        rustix::fs::fcntl_setfl(&file, flags - rustix::fs::OFlags::NONBLOCK)?;
    }
    Ok(file)
}

/// Parses JSON, refusing an object that repeats a key (serde_json keeps the last one
/// silently; TOML refuses, and so does this). Nesting is bounded by serde_json's
/// recursion limit (128).
fn parse_json(text: &str) -> Result<Value> {
    use serde::Deserialize;
    let mut de = serde_json::Deserializer::from_str(text);
    let Unique(value) = Unique::deserialize(&mut de)
        .and_then(|v| de.end().map(|()| v))
        .map_err(|e| Error::Config(format!("invalid JSON: {}", brief(&e.to_string()))))?;
    Ok(value)
}

/// A JSON value whose objects hold each key once.
struct Unique(Value);

impl<'de> Deserialize<'de> for Unique {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        d.deserialize_any(UniqueVisitor).map(Unique)
    }
}

struct UniqueVisitor;

impl<'de> serde::de::Visitor<'de> for UniqueVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> std::result::Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> std::result::Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_u64<E>(self, v: u64) -> std::result::Result<Value, E> {
        Ok(Value::from(v))
    }
    fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<Value, E> {
        serde_json::Number::from_f64(v)
            .map(Value::Number)
            .ok_or_else(|| E::custom(format!("{v} is not a finite number")))
    }
    fn visit_str<E>(self, v: &str) -> std::result::Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> std::result::Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_none<E>(self) -> std::result::Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: serde::de::SeqAccess<'de>>(
        self,
        mut seq: A,
    ) -> std::result::Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(Unique(v)) = seq.next_element()? {
            items.push(v);
        }
        Ok(Value::Array(items))
    }
    fn visit_map<A: serde::de::MapAccess<'de>>(
        self,
        mut access: A,
    ) -> std::result::Result<Value, A::Error> {
        let mut map = Map::new();
        while let Some(key) = access.next_key::<String>()? {
            let Unique(value) = access.next_value()?;
            if map.contains_key(&key) {
                return Err(serde::de::Error::custom(format!(
                    "duplicate key {}",
                    brief(&format!("{key:?}"))
                )));
            }
            map.insert(key, value);
        }
        Ok(Value::Object(map))
    }
}

/// A TOML table as JSON, saying which key holds a value JSON cannot (a NaN or infinite
/// float: `min_step = nan` is "min_step: expected a finite number, got nan", not `null`).
fn toml_to_json(value: toml::Value, path: &str) -> Result<Value> {
    Ok(match value {
        toml::Value::String(s) => Value::String(s),
        toml::Value::Integer(i) => Value::from(i),
        toml::Value::Float(f) => match serde_json::Number::from_f64(f) {
            Some(n) => Value::Number(n),
            None => {
                return Err(Error::Config(format!(
                    "{path}: expected a finite number, got {f}"
                )));
            }
        },
        toml::Value::Boolean(b) => Value::Bool(b),
        toml::Value::Datetime(d) => Value::String(d.to_string()),
        toml::Value::Array(items) => Value::Array(
            items
                .into_iter()
                .enumerate()
                .map(|(i, v)| toml_to_json(v, &format!("{path}[{i}]")))
                .collect::<Result<_>>()?,
        ),
        toml::Value::Table(table) => Value::Object(toml_table(table, Some(path))?),
    })
}

fn toml_table(table: toml::Table, parent: Option<&str>) -> Result<Map<String, Value>> {
    let mut map = Map::new();
    for (key, value) in table {
        let path = match parent {
            Some(p) => format!("{p}.{key}"),
            None => key.clone(),
        };
        let value = toml_to_json(value, &path)?;
        map.insert(key, value);
    }
    Ok(map)
}

impl Config {
    /// Reads a `.toml` or `.json` file (by extension; other extensions are tried as JSON,
    /// then TOML) of at most [`MAX_CONFIG_BYTES`]. JSON holding the reference
    /// implementation's keys is read as such.
    pub fn from_path(path: impl AsRef<std::path::Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = read_capped(path)?;
        let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
        let parsed = match ext {
            "toml" => Config::from_toml_str(&text),
            "json" => Config::from_json_str(&text),
            _ => Config::from_json_str(&text).or_else(|_| Config::from_toml_str(&text)),
        };
        parsed.map_err(|e| {
            Error::Config(format!(
                "{}: {}",
                brief(&path.display().to_string()),
                strip_prefix(&e)
            ))
        })
    }

    /// Reads the project's TOML format.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let table: toml::Table = toml::from_str(text)
            .map_err(|e| Error::Config(format!("invalid TOML: {}", brief(&e.to_string()))))?;
        Config::from_map(toml_table(table, None)?)
    }

    /// Reads JSON: the project's format (same keys as the TOML), or the reference
    /// implementation's `prune_v2_config.json` verbatim. A repeated key is an error.
    pub fn from_json_str(text: &str) -> Result<Self> {
        match parse_json(text)? {
            Value::Object(map) => Config::from_json_map(map),
            _ => Err(Error::Config("expected a JSON object".into())),
        }
    }

    /// A parsed JSON object: the reference's format when [`is_reference`] says so, else
    /// the project's.
    pub fn from_json_map(map: Map<String, Value>) -> Result<Self> {
        if is_reference(&map) {
            Config::from_reference(&map)
        } else {
            Config::from_map(map)
        }
    }
}

fn strip_prefix(e: &Error) -> String {
    match e {
        Error::Config(m) => m.clone(),
        other => other.to_string(),
    }
}
