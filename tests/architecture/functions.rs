//! Function lengths: each `fn` from its line to the brace that closes its body, in lines.

use super::files::code_of;

/// A function of a file: its name, first line (1-based) and length in lines.
#[derive(Debug, PartialEq)]
pub struct Function {
    pub name: String,
    pub line: usize,
    pub lines: usize,
}

/// The name of the function a line starts, if it starts one (`pub(crate) async fn x<…>(`).
fn fn_name(code: &str) -> Option<String> {
    let mut words = code.split_whitespace().peekable();
    while let Some(w) = words.peek() {
        let modifier =
            w.starts_with("pub") || ["async", "const", "unsafe", "extern", "\"\"", "default"].contains(w);
        if !modifier {
            break;
        }
        words.next();
    }
    if words.next()? != "fn" {
        return None;
    }
    let name: String = words
        .next()?
        .chars()
        .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
        .collect();
    (!name.is_empty()).then_some(name)
}

/// Every function with a body in `code` (test items already blanked), nested ones too.
pub fn functions(code: &[String]) -> Vec<Function> {
    let lines: Vec<String> = code.iter().map(|l| code_of(l)).collect();
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let Some(name) = fn_name(l) else { continue };
        let (mut depth, mut j) = (0i32, i);
        let mut opened = false;
        while j < lines.len() {
            let c = &lines[j];
            if !opened && c.trim_end().ends_with(';') && !c.contains('{') {
                break;
            }
            for ch in c.chars() {
                match ch {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if opened && depth <= 0 {
                break;
            }
            j += 1;
        }
        if opened {
            out.push(Function {
                name,
                line: i + 1,
                lines: j - i + 1,
            });
        }
    }
    out
}
