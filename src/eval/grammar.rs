//! The call grammar of names that carry parameters: `NAME` or `NAME(key=value, key=value, ...)`.
//!
//! ```text
//! call  := ws NAME ws [ "(" ws param ( ws "," ws param )* ws ")" ws ]
//! param := KEY ws "=" ws VALUE
//! NAME  := word            (`fixed:24`, `tempowam`, `auto-horizon`, `zoo/fastwam-s2`)
//! KEY   := [a-z_]+
//! VALUE := word            (`0.8`, `8`, `slice`)
//! word  := one or more characters other than whitespace, `(`, `)`, `,` and `=`
//! ws    := whitespace, possibly none
//! ```
//!
//! Duplicate keys, empty values, empty or unbalanced parentheses and trailing text are errors.
//! This module only splits a call into its name and `(key, value)` pairs, in the order written;
//! what the name and the keys mean (and how values are typed) is up to the caller
//! ([`SchemeSpec`](super::SchemeSpec) for execution schemes).

use tempo_core::{Error, Result};

/// The grammar in one phrase, as every refusal quotes it.
pub const GRAMMAR: &str = "NAME or NAME(key=value, ...)";

/// Splits `s` (`NAME` or `NAME(key=value, ...)`) into the name and its `(key, value)` pairs in the
/// order written; errors are [`Error::Config`] of field `scheme` and quote the grammar.
///
/// ```
/// let (name, args) = tempowam::eval::parse_call(" tempowam ( threshold = 0.8, n_p=8 ) ").unwrap();
/// assert_eq!(name, "tempowam");
/// assert_eq!(args, [("threshold".into(), "0.8".into()), ("n_p".into(), "8".into())]);
/// assert!(tempowam::eval::parse_call("tempowam(n_p=8").is_err());
/// ```
pub fn parse_call(s: &str) -> Result<(String, Vec<(String, String)>)> {
    CallSyntax::new("scheme", "").parse(s)
}

/// Where a call is read, for its errors: the config field it fills and the valid forms to list
/// after the grammar (`""` for none).
#[derive(Debug, Clone, Copy)]
pub struct CallSyntax<'a> {
    /// The field named in errors (`scheme`, `backbone`).
    pub field: &'a str,
    /// The forms the field accepts, quoted after the grammar in every refusal
    /// (`fixed:K, tempowam(n_p=8), ...`).
    pub forms: &'a str,
}

impl<'a> CallSyntax<'a> {
    /// The syntax of `field`, whose refusals list `forms`.
    pub const fn new(field: &'a str, forms: &'a str) -> Self {
        CallSyntax { field, forms }
    }

    /// Splits `s` as [`parse_call`] does, with this syntax's field and forms in its errors.
    pub fn parse(&self, s: &str) -> Result<(String, Vec<(String, String)>)> {
        Cursor { s, pos: 0 }.call().map_err(|reason| self.refuse(s, reason))
    }

    /// The refusal of `s` for `reason`: `field` is `s`: reason; use NAME or NAME(key=value, ...): forms.
    pub fn refuse(&self, s: &str, reason: impl std::fmt::Display) -> Error {
        let forms = if self.forms.is_empty() { String::new() } else { format!(": {}", self.forms) };
        Error::config(self.field, format!("is `{s}`: {reason}; use {GRAMMAR}{forms}"))
    }
}

/// A position in the text being split.
struct Cursor<'s> {
    s: &'s str,
    pos: usize,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<char> {
        self.s[self.pos..].chars().next()
    }

    fn bump(&mut self) {
        if let Some(c) = self.peek() {
            self.pos += c.len_utf8();
        }
    }

    fn skip_ws(&mut self) {
        while self.peek().is_some_and(char::is_whitespace) {
            self.bump();
        }
    }

    /// A maximal run of word characters (possibly empty).
    fn word(&mut self) -> &str {
        let start = self.pos;
        while self.peek().is_some_and(|c| !c.is_whitespace() && !"(),=".contains(c)) {
            self.bump();
        }
        &self.s[start..self.pos]
    }

    /// What is left, for errors.
    fn rest(&self) -> &str {
        self.s[self.pos..].trim_end()
    }

    fn call(&mut self) -> std::result::Result<(String, Vec<(String, String)>), String> {
        self.skip_ws();
        if self.peek().is_none() {
            return Err("it is empty".into());
        }
        let name = self.word().to_string();
        if name.is_empty() {
            return Err(format!("`{}` comes before any NAME", self.rest()));
        }
        self.skip_ws();
        let mut args: Vec<(String, String)> = Vec::new();
        match self.peek() {
            None => return Ok((name, args)),
            Some('(') => self.bump(),
            Some(')') => return Err(format!("unbalanced parentheses: `)` after `{name}` closes no `(`")),
            Some(_) => {
                return Err(format!("`{}` follows `{name}`: parameters go in parentheses", self.rest()));
            }
        }
        self.skip_ws();
        if self.peek() == Some(')') {
            return Err(format!("the parentheses after `{name}` are empty: write `{name}` alone"));
        }
        loop {
            self.skip_ws();
            let key = self.word().to_string();
            if key.is_empty() {
                return Err(match self.peek() {
                    None => "unbalanced parentheses: `(` is never closed".into(),
                    Some(',' | ')') => "a parameter is empty: write key=value between the commas".into(),
                    Some(c) => format!("`{c}` where a key was expected"),
                });
            }
            if !key.chars().all(|c| c.is_ascii_lowercase() || c == '_') {
                return Err(format!("`{key}` is not a key: keys are lowercase letters and `_`"));
            }
            self.skip_ws();
            if self.peek() != Some('=') {
                return Err(format!("key `{key}` has no `=value`"));
            }
            self.bump();
            self.skip_ws();
            let value = self.word().to_string();
            if value.is_empty() {
                return Err(format!("key `{key}` has an empty value"));
            }
            if args.iter().any(|(k, _)| *k == key) {
                return Err(format!("key `{key}` is given twice: give each key once"));
            }
            args.push((key, value));
            self.skip_ws();
            match self.peek() {
                Some(',') => self.bump(),
                Some(')') => {
                    self.bump();
                    break;
                }
                None => return Err("unbalanced parentheses: `(` is never closed".into()),
                Some(_) => {
                    return Err(format!("`{}` follows a value: separate parameters with `,`", self.rest()));
                }
            }
        }
        self.skip_ws();
        match self.peek() {
            None => Ok((name, args)),
            Some(')') => Err("unbalanced parentheses: a `)` too many".into()),
            Some(_) => Err(format!("`{}` follows the closing `)`", self.rest())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pairs(args: &[(&str, &str)]) -> Vec<(String, String)> {
        args.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
    }

    #[test]
    fn names_and_parameters_split_with_any_whitespace_around_tokens() {
        assert_eq!(parse_call("aac").unwrap(), ("aac".into(), vec![]));
        assert_eq!(parse_call("  fixed:24 ").unwrap(), ("fixed:24".into(), vec![]));
        let want = ("tempowam".to_string(), pairs(&[("threshold", "0.8"), ("n_p", "8")]));
        for s in [
            "tempowam(threshold=0.8, n_p=8)",
            "tempowam(threshold=0.8,n_p=8)",
            " tempowam ( threshold = 0.8 ,\tn_p = 8 ) ",
        ] {
            assert_eq!(parse_call(s).unwrap(), want, "{s}");
        }
        let (name, args) = parse_call("auto-horizon(rate_span=slice)").unwrap();
        assert_eq!((name.as_str(), args), ("auto-horizon", pairs(&[("rate_span", "slice")])));
        let (name, _) = parse_call("zoo/fastwam-s2(strength=0.9)").unwrap();
        assert_eq!(name, "zoo/fastwam-s2");
    }

    #[test]
    fn malformed_calls_are_refused_with_the_grammar() {
        let cases = [
            ("", "it is empty"),
            ("   ", "it is empty"),
            ("(n_p=8)", "comes before any NAME"),
            ("tempowam(n_p=8", "`(` is never closed"),
            ("tempowam(n_p=8,", "`(` is never closed"),
            ("tempowam(", "`(` is never closed"),
            ("tempowam)", "closes no `(`"),
            ("tempowam(n_p=8))", "a `)` too many"),
            ("tempowam(n_p=8) x", "`x` follows the closing `)`"),
            ("tempowam x", "`x` follows `tempowam`"),
            ("tempowam()", "parentheses after `tempowam` are empty"),
            ("tempowam(n_p=8,,threshold=1)", "a parameter is empty"),
            ("tempowam(n_p=8,)", "a parameter is empty"),
            ("tempowam(n_p=)", "key `n_p` has an empty value"),
            ("tempowam(n_p)", "key `n_p` has no `=value`"),
            ("tempowam(=8)", "`=` where a key was expected"),
            ("tempowam(N_p=8)", "`N_p` is not a key"),
            ("tempowam(n_p=8 threshold=1)", "separate parameters with `,`"),
            ("tempowam(n_p=8, n_p=9)", "key `n_p` is given twice"),
            ("tempowam(n_p=(8))", "key `n_p` has an empty value"),
        ];
        for (s, want) in cases {
            let err = parse_call(s).unwrap_err();
            let msg = err.to_string();
            assert!(matches!(err, Error::Config { ref field, .. } if field == "scheme"), "{s}: {msg}");
            assert!(msg.contains(want), "{s}: {msg}");
            assert!(msg.contains("use NAME or NAME(key=value, ...)"), "{s}: {msg}");
        }
        let err = CallSyntax::new("backbone", "mock, planner(strength=0.9)").parse("planner(").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("`backbone` is `planner(`"), "{msg}");
        assert!(msg.ends_with("fix the value in your config file or flags"), "{msg}");
        assert!(msg.contains("use NAME or NAME(key=value, ...): mock, planner(strength=0.9)"), "{msg}");
    }

    #[test]
    fn non_ascii_text_never_splits_a_character() {
        for s in ["é", "tempowam(é=1)", "tempowam(n_p=é", "tempowam(n_p=8)é", "ü(", "a(b=c)\u{00a0}"] {
            let _ = parse_call(s);
        }
        assert_eq!(parse_call("a(b=ü)").unwrap().1, pairs(&[("b", "ü")]));
    }
}
