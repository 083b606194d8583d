//! A requested target: `tag:ID` or a part name, parsed exactly.

/// A requested target.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// The object carrying this tag id (`tag:ID`).
    Tag(usize),
    /// A part of the library, by name.
    Part(String),
}

impl Target {
    /// Parses `tag:ID` (a decimal `u32` and nothing else around it) or a part name; the message
    /// says what is wrong otherwise.
    pub fn parse(s: &str) -> Result<Target, String> {
        match s.strip_prefix("tag:") {
            Some(id) => {
                let ok = !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit());
                match id.parse::<u32>() {
                    Ok(n) if ok => Ok(Target::Tag(n as usize)),
                    _ => Err(format!("target `{s}`: `tag:` takes a tag id 0–{}", u32::MAX)),
                }
            }
            None if s.is_empty() || s.trim() != s => Err(format!(
                "target `{s}`: give a part name or tag:ID (no surrounding spaces)"
            )),
            None => Ok(Target::Part(s.to_string())),
        }
    }
}

impl std::fmt::Display for Target {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Target::Tag(id) => write!(f, "tag:{id}"),
            Target::Part(name) => f.write_str(name),
        }
    }
}
