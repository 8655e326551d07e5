//! Finds where a field sits in RON source text, so validation errors (which know the field's
//! path, not its place) can name the line and column.
//!
//! A small structural scanner: it skips strings, chars and comments, keeps a stack of open
//! brackets, and tracks for each the last `key:` seen and the element index (commas). The
//! path of a `key:` token is the list of those per-level segments; the best answer is the
//! exact path, else the deepest prefix of it that exists (a field left to its default points
//! at the struct that omits it).

/// One step of a field path.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Seg {
    /// A struct field.
    Key(String),
    /// A list or tuple element.
    Index(usize),
}

/// Parses `groups[1].aircraft.bank_limit_deg` into segments.
pub fn parse_path(path: &str) -> Vec<Seg> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let mut rest = part;
        if let Some(i) = rest.find('[') {
            if i > 0 {
                out.push(Seg::Key(rest[..i].to_string()));
            }
            rest = &rest[i..];
            while let Some(stripped) = rest.strip_prefix('[') {
                let end = stripped.find(']').unwrap_or(stripped.len());
                if let Ok(n) = stripped[..end].parse() {
                    out.push(Seg::Index(n));
                }
                rest = stripped.get(end + 1..).unwrap_or("");
            }
        } else if !rest.is_empty() {
            out.push(Seg::Key(rest.to_string()));
        }
    }
    out
}

struct Frame {
    key: Option<String>,
    index: usize,
    start: (usize, usize),
}

/// 1-based (line, column) of the field at `path` (see module docs), or of the start of the
/// text when nothing matches.
pub fn locate(text: &str, path: &str) -> (usize, usize) {
    let target = parse_path(path);
    let chars: Vec<char> = text.chars().collect();
    let mut line = 1usize;
    let mut col = 1usize;
    let mut stack: Vec<Frame> = Vec::new();
    let mut best: (usize, (usize, usize)) = (0, (1, 1));
    let mut i = 0usize;
    let advance = |c: char, line: &mut usize, col: &mut usize| {
        if c == '\n' {
            *line += 1;
            *col = 1;
        } else {
            *col += 1;
        }
    };
    let path_of = |stack: &[Frame]| -> Vec<Seg> {
        stack
            .iter()
            .map(|f| match &f.key {
                Some(k) => Seg::Key(k.clone()),
                None => Seg::Index(f.index),
            })
            .collect()
    };
    let score = |p: &[Seg]| -> usize {
        if p.len() <= target.len() && p == &target[..p.len()] {
            p.len()
        } else {
            0
        }
    };
    while i < chars.len() {
        let c = chars[i];
        // Comments.
        if c == '/' && chars.get(i + 1) == Some(&'/') {
            while i < chars.len() && chars[i] != '\n' {
                advance(chars[i], &mut line, &mut col);
                i += 1;
            }
            continue;
        }
        if c == '/' && chars.get(i + 1) == Some(&'*') {
            while i < chars.len() && !(chars[i] == '*' && chars.get(i + 1) == Some(&'/')) {
                advance(chars[i], &mut line, &mut col);
                i += 1;
            }
            i += 2;
            col += 2;
            continue;
        }
        if c == '"' {
            advance(c, &mut line, &mut col);
            i += 1;
            while i < chars.len() && chars[i] != '"' {
                if chars[i] == '\\' {
                    advance(chars[i], &mut line, &mut col);
                    i += 1;
                }
                if i < chars.len() {
                    advance(chars[i], &mut line, &mut col);
                    i += 1;
                }
            }
            advance('"', &mut line, &mut col);
            i += 1;
            continue;
        }
        if c == '#' && chars.get(i + 1) == Some(&'!') {
            // #![enable(...)] attribute: skip to the closing bracket.
            while i < chars.len() && chars[i] != ']' {
                advance(chars[i], &mut line, &mut col);
                i += 1;
            }
            continue;
        }
        match c {
            '(' | '[' | '{' => {
                if let Some(top) = stack.last() {
                    // The element/field that this bracket opens.
                    let p = path_of(&stack);
                    let _ = top;
                    let sc = score(&p);
                    if sc > best.0 {
                        best = (sc, (line, col));
                    }
                }
                stack.push(Frame {
                    key: None,
                    index: 0,
                    start: (line, col),
                });
            }
            ')' | ']' | '}' => {
                stack.pop();
            }
            ',' => {
                if let Some(top) = stack.last_mut() {
                    top.index += 1;
                    top.key = None;
                }
            }
            c if c.is_alphabetic() || c == '_' => {
                let start = (line, col);
                let mut j = i;
                let mut ident = String::new();
                while j < chars.len() && (chars[j].is_alphanumeric() || chars[j] == '_') {
                    ident.push(chars[j]);
                    j += 1;
                }
                let mut k = j;
                while k < chars.len() && chars[k].is_whitespace() {
                    k += 1;
                }
                let is_key = chars.get(k) == Some(&':') && chars.get(k + 1) != Some(&':');
                for ch in &chars[i..j] {
                    advance(*ch, &mut line, &mut col);
                }
                i = j;
                if is_key {
                    if let Some(top) = stack.last_mut() {
                        top.key = Some(ident);
                    }
                    let p = path_of(&stack);
                    let sc = score(&p);
                    if sc > best.0 {
                        best = (sc, start);
                    }
                    if sc == target.len() && sc > 0 {
                        return start;
                    }
                }
                continue;
            }
            _ => {}
        }
        advance(c, &mut line, &mut col);
        i += 1;
    }
    let _ = stack.first().map(|f| f.start);
    best.1
}
