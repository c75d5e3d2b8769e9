//! Reading a spanned TOML document while collecting *every* problem.
//!
//! serde stops at the first error; a person fixing a configuration wants the
//! whole list, each with its line and column. So the document is parsed into
//! toml's spanned tree and walked by [`Section`], which takes keys one by one
//! (recording what it expected when a value is wrong) and, when finished,
//! reports every key nobody asked for: a typo is never silently ignored.
//!
//! It is an invariant that a `Section` getter never fails: it records a
//! [`Problem`] and returns `None`, so reading goes on and finds the rest.

use std::borrow::Cow;
use std::fmt;
use std::ops::Range;

use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// One thing wrong with a configuration file.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    /// The file (or `<embedded default>`).
    pub(crate) origin: String,
    /// 1-based line and column of the offending text.
    pub(crate) line: usize,
    pub(crate) column: usize,
    /// Dotted key, e.g. `side.left.ptu.baud`.
    pub(crate) key: String,
    /// What the program expected there.
    pub(crate) expected: String,
    /// What it found instead.
    pub(crate) found: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: `{}`: expected {}, found {}",
            self.origin, self.line, self.column, self.key, self.expected, self.found
        )
    }
}

/// Where problems go while a document is read, and how byte offsets become
/// line and column.
pub(crate) struct Problems<'s> {
    origin: String,
    source: &'s str,
    list: Vec<Problem>,
    /// Reads a file the document names (relative to the document's folder).
    files: Option<ReadFile<'s>>,
}

/// Reads a file a configuration names, by the path written in it; the error
/// says why it could not.
pub(crate) type ReadFile<'s> = &'s dyn Fn(&str) -> Result<String, String>;

impl<'s> Problems<'s> {
    pub(crate) fn new(origin: &str, source: &'s str) -> Self {
        Problems {
            origin: origin.to_string(),
            source,
            list: Vec::new(),
            files: None,
        }
    }

    /// Problems of a document that may name other files, read by `files`.
    pub(crate) fn with_files(mut self, files: ReadFile<'s>) -> Self {
        self.files = Some(files);
        self
    }

    /// The text of the file at `path` (as written in the document).
    pub(crate) fn read_file(&self, path: &str) -> Result<String, String> {
        match self.files {
            Some(files) => files(path),
            None => Err(
                "a file relative to the configuration file, and this configuration is not \
                 read from a file"
                    .to_string(),
            ),
        }
    }

    pub(crate) fn push(&mut self, span: Range<usize>, key: &str, expected: &str, found: String) {
        let (line, column) = line_column(self.source, span.start);
        self.list.push(Problem {
            origin: self.origin.clone(),
            line,
            column,
            key: key.to_string(),
            expected: expected.to_string(),
            found,
        });
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    pub(crate) fn into_vec(self) -> Vec<Problem> {
        self.list
    }
}

/// 1-based line and column (in characters) of a byte offset.
pub(crate) fn line_column(source: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(source.len());
    let before = source.get(..offset).unwrap_or(source);
    let line = before.matches('\n').count() + 1;
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// Parses a document; syntax errors become problems (all of them that toml's
/// recovering parser finds).
pub(crate) fn parse_document<'s>(
    source: &'s str,
    problems: &mut Problems<'s>,
) -> Spanned<DeTable<'s>> {
    let (table, errors) = DeTable::parse_recoverable(source);
    for error in errors {
        let span = error.span().unwrap_or(0..0);
        let message = error.message().trim().replace('\n', " ");
        problems.push(span, "", "valid TOML", message);
    }
    table
}

/// Short description of a TOML value for "found ..." messages.
pub(crate) fn describe(value: &DeValue<'_>) -> String {
    match value {
        DeValue::String(s) => format!("the string {s:?}"),
        DeValue::Integer(i) => format!("the integer {i}"),
        DeValue::Float(x) => format!("the number {x}"),
        DeValue::Boolean(b) => format!("the boolean {b}"),
        DeValue::Datetime(d) => format!("the date-time {d}"),
        DeValue::Array(a) => format!("an array of {} items", a.len()),
        DeValue::Table(_) => "a table".to_string(),
    }
}

fn as_f64(value: &DeValue<'_>) -> Option<f64> {
    match value {
        DeValue::Float(x) => x.as_str().parse::<f64>().ok(),
        DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
            .ok()
            .map(|v| v as f64),
        _ => None,
    }
}

pub(super) fn as_i64(value: &DeValue<'_>) -> Option<i64> {
    match value {
        DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix()).ok(),
        _ => None,
    }
}

/// One table of the document being read.
pub(crate) struct Section<'a, 's> {
    path: String,
    table: &'a DeTable<'s>,
    span: Range<usize>,
    taken: Vec<String>,
}

impl<'a, 's> Section<'a, 's> {
    pub(crate) fn root(document: &'a Spanned<DeTable<'s>>) -> Self {
        Section {
            path: String::new(),
            table: document.get_ref(),
            span: document.span(),
            taken: Vec::new(),
        }
    }

    /// Dotted path of a key of this section.
    pub(crate) fn key_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    pub(crate) fn path(&self) -> &str {
        &self.path
    }

    pub(crate) fn span(&self) -> Range<usize> {
        self.span.clone()
    }

    fn take(&mut self, key: &str) -> Option<&'a Spanned<DeValue<'s>>> {
        self.taken.push(key.to_string());
        self.table.get(key)
    }

    /// Span of a key's value, or of the section when the key is absent.
    pub(crate) fn span_of(&self, key: &str) -> Range<usize> {
        self.table.get(key).map_or(self.span.clone(), |v| v.span())
    }

    /// Whether the key is present (without taking it).
    pub(crate) fn has(&self, key: &str) -> bool {
        self.table.contains_key(key)
    }

    fn missing(&self, key: &str, expected: &str, problems: &mut Problems<'_>) {
        let found = if self.path.is_empty() {
            "nothing: the key is missing".to_string()
        } else {
            format!("nothing: the key is missing from [{}]", self.path)
        };
        problems.push(self.span.clone(), &self.key_path(key), expected, found);
    }

    /// A required value read by `convert`, which returns `None` when the value
    /// has the wrong type or range; `expected` words the message.
    pub(crate) fn required<T>(
        &mut self,
        key: &str,
        expected: &str,
        problems: &mut Problems<'_>,
        convert: impl FnOnce(&DeValue<'s>) -> Option<T>,
    ) -> Option<T> {
        match self.take(key) {
            None => {
                self.missing(key, expected, problems);
                None
            }
            Some(value) => {
                let converted = convert(value.get_ref());
                if converted.is_none() {
                    problems.push(
                        value.span(),
                        &self.key_path(key),
                        expected,
                        describe(value.get_ref()),
                    );
                }
                converted
            }
        }
    }

    /// An optional value: absent gives `default`.
    pub(crate) fn optional<T>(
        &mut self,
        key: &str,
        default: T,
        expected: &str,
        problems: &mut Problems<'_>,
        convert: impl FnOnce(&DeValue<'s>) -> Option<T>,
    ) -> Option<T> {
        if self.has(key) {
            self.required(key, expected, problems, convert)
        } else {
            self.taken.push(key.to_string());
            Some(default)
        }
    }

    /// A number in `[min, max]` (integers are accepted where a number is).
    pub(crate) fn number(
        &mut self,
        key: &str,
        min: f64,
        max: f64,
        problems: &mut Problems<'_>,
    ) -> Option<f64> {
        let expected = range_words("a number", min, max);
        self.required(key, &expected, problems, |v| {
            as_f64(v).filter(|x| x.is_finite() && *x >= min && *x <= max)
        })
    }

    /// An integer in `[min, max]`.
    pub(crate) fn integer(
        &mut self,
        key: &str,
        min: i64,
        max: i64,
        problems: &mut Problems<'_>,
    ) -> Option<i64> {
        let expected = format!("an integer from {min} to {max}");
        self.required(key, &expected, problems, |v| {
            as_i64(v).filter(|x| *x >= min && *x <= max)
        })
    }

    pub(crate) fn boolean(&mut self, key: &str, problems: &mut Problems<'_>) -> Option<bool> {
        self.required(key, "true or false", problems, |v| match v {
            DeValue::Boolean(b) => Some(*b),
            _ => None,
        })
    }

    pub(crate) fn string(&mut self, key: &str, problems: &mut Problems<'_>) -> Option<String> {
        self.required(key, "a string", problems, |v| match v {
            DeValue::String(s) => Some(s.to_string()),
            _ => None,
        })
    }

    /// One of a fixed set of words.
    pub(crate) fn choice(
        &mut self,
        key: &str,
        choices: &[&str],
        problems: &mut Problems<'_>,
    ) -> Option<String> {
        let expected = format!("one of {}", quoted_list(choices));
        self.required(key, &expected, problems, |v| match v {
            DeValue::String(s) if choices.contains(&s.as_ref()) => Some(s.to_string()),
            _ => None,
        })
    }

    /// An array of integers, each in `[min, max]`, at least one.
    pub(crate) fn integer_list(
        &mut self,
        key: &str,
        min: i64,
        max: i64,
        problems: &mut Problems<'_>,
    ) -> Option<Vec<i64>> {
        let expected = format!("a non-empty array of integers from {min} to {max}");
        self.required(key, &expected, problems, |v| match v {
            DeValue::Array(items) if !items.is_empty() => items
                .iter()
                .map(|item| as_i64(item.get_ref()).filter(|x| *x >= min && *x <= max))
                .collect(),
            _ => None,
        })
    }

    /// A sub-table; missing gives a problem and `None`.
    pub(crate) fn table(
        &mut self,
        key: &str,
        problems: &mut Problems<'_>,
    ) -> Option<Section<'a, 's>> {
        let path = self.key_path(key);
        match self.take(key) {
            None => {
                self.missing(key, &format!("a table [{path}]"), problems);
                None
            }
            Some(value) => match value.get_ref() {
                DeValue::Table(table) => Some(Section {
                    path,
                    table,
                    span: value.span(),
                    taken: Vec::new(),
                }),
                other => {
                    problems.push(value.span(), &path, "a table", describe(other));
                    None
                }
            },
        }
    }

    /// An optional sub-table.
    pub(crate) fn optional_table(
        &mut self,
        key: &str,
        problems: &mut Problems<'_>,
    ) -> Option<Section<'a, 's>> {
        if self.has(key) {
            self.table(key, problems)
        } else {
            self.taken.push(key.to_string());
            None
        }
    }

    /// The sub-tables of this section in file order, each with its name; for
    /// sections whose keys are names chosen by the user (`[side.left]`).
    pub(crate) fn named_tables(
        &mut self,
        problems: &mut Problems<'_>,
    ) -> Vec<(String, Section<'a, 's>)> {
        let mut out = Vec::new();
        for (name, value) in self.table.iter() {
            let name: &Cow<'_, str> = name.get_ref();
            self.taken.push(name.to_string());
            let path = self.key_path(name);
            match value.get_ref() {
                DeValue::Table(table) => out.push((
                    name.to_string(),
                    Section {
                        path,
                        table,
                        span: value.span(),
                        taken: Vec::new(),
                    },
                )),
                other => problems.push(value.span(), &path, "a table", describe(other)),
            }
        }
        out
    }

    /// Reports every key of this section that was never taken.
    pub(crate) fn finish(self, problems: &mut Problems<'_>) {
        for (key, value) in self.table.iter() {
            let name: &str = key.get_ref();
            if !self.taken.iter().any(|t| t == name) {
                let known: Vec<&str> = self.taken.iter().map(String::as_str).collect();
                let expected = match closest(name, &known) {
                    Some(guess) => format!("a known key (did you mean `{guess}`?)"),
                    None if known.is_empty() => "no keys here".to_string(),
                    None => format!("one of the keys {}", quoted_list(&known)),
                };
                problems.push(
                    key.span(),
                    &self.key_path(name),
                    &expected,
                    format!("the unknown key `{name}` = {}", describe(value.get_ref())),
                );
            }
        }
    }
}

fn range_words(what: &str, min: f64, max: f64) -> String {
    match (min.is_finite(), max.is_finite()) {
        (true, true) => format!("{what} from {min} to {max}"),
        (true, false) if min == 0.0 => format!("{what} >= 0"),
        (true, false) => format!("{what} >= {min}"),
        (false, true) => format!("{what} <= {max}"),
        (false, false) => what.to_string(),
    }
}

fn quoted_list(items: &[&str]) -> String {
    items
        .iter()
        .map(|s| format!("\"{s}\""))
        .collect::<Vec<_>>()
        .join(", ")
}

/// The known key nearest to a misspelt one, if it is near enough to be a typo.
fn closest<'k>(name: &str, known: &[&'k str]) -> Option<&'k str> {
    known
        .iter()
        .map(|k| (edit_distance(name, k), *k))
        .filter(|(d, k)| *d <= 2.max(k.len() / 4))
        .min()
        .map(|(_, k)| k)
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut previous = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let substitution = previous + usize::from(ca != *cb);
            previous = row[j + 1];
            row[j + 1] = substitution.min(row[j] + 1).min(previous + 1);
        }
    }
    row[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_count_from_one() {
        let text = "a = 1\nbb = 2\n";
        assert_eq!(line_column(text, 0), (1, 1));
        assert_eq!(line_column(text, 6), (2, 1));
        assert_eq!(line_column(text, 9), (2, 4));
    }

    #[test]
    fn edit_distance_counts_single_edits() {
        assert_eq!(edit_distance("baud", "baud"), 0);
        assert_eq!(edit_distance("buad", "baud"), 2);
        assert_eq!(edit_distance("frame_rate", "frame_rate_hz"), 3);
    }

    #[test]
    fn unknown_and_wrong_keys_are_all_reported() {
        let text = "speed_deg_s = \"fast\"\ncount = 3\ntypo_key = 1\n";
        let mut problems = Problems::new("t.toml", text);
        let doc = parse_document(text, &mut problems);
        let mut root = Section::root(&doc);
        assert_eq!(root.number("speed_deg_s", 0.0, 10.0, &mut problems), None);
        assert_eq!(root.integer("count", 0, 10, &mut problems), Some(3));
        assert_eq!(root.integer("missing", 0, 10, &mut problems), None);
        root.finish(&mut problems);
        let list = problems.into_vec();
        assert_eq!(list.len(), 3, "{list:?}");
        assert_eq!(list[0].key, "speed_deg_s");
        assert_eq!(list[0].found, "the string \"fast\"");
        assert_eq!((list[0].line, list[0].column), (1, 15));
        assert_eq!(list[1].key, "missing");
        assert_eq!(list[2].key, "typo_key");
        assert_eq!((list[2].line, list[2].column), (3, 1));
    }
}
