//! The names users give catalog objects (snapshots, label sets): one character set, checked
//! in one place, so that a name can never leave the catalog root when a path is built from it
//! (`..`, `/`, an absolute path, NUL) and reads back as it was written (a Delta partition
//! value stores it percent-encoded; [`partition_value`] decodes it, older encoded names
//! included).

use crate::error::{Error, Result};

/// The longest name, in bytes.
pub const NAME_MAX_LEN: usize = 100;

/// What a name is made of: ASCII letters and digits, then any of those and `.`, `_`, `-`, `+`,
/// at most [`NAME_MAX_LEN`] long. The first character is a letter or digit, so no name is a
/// dot folder (`.`, `..`), a hidden file or a command-line flag.
pub const NAME_RULE: &str =
    "1 to 100 characters of A-Z a-z 0-9 . _ - +, starting with a letter or a digit";

/// Refuses a `kind` name (`snapshot`, `label set`) outside [`NAME_RULE`].
pub fn check_name(kind: &'static str, name: &str) -> Result<()> {
    let ok_char = |c: char| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-' | '+');
    let ok = !name.is_empty()
        && name.len() <= NAME_MAX_LEN
        && name.starts_with(|c: char| c.is_ascii_alphanumeric())
        && name.chars().all(ok_char);
    if ok {
        Ok(())
    } else {
        Err(Error::BadName {
            kind,
            name: name.into(),
            rule: NAME_RULE,
        })
    }
}

/// The value of a Delta partition folder name (`label_set=a%2Fb` → `a/b`): percent-decoded as
/// Delta writers encode it; a value that does not decode to UTF-8 is kept as stored.
pub fn partition_value(stored: &str) -> String {
    match percent_encoding::percent_decode_str(stored).decode_utf8() {
        Ok(v) => v.into_owned(),
        Err(_) => stored.to_owned(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_that_could_leave_the_root_or_read_back_otherwise_are_refused() {
        for good in [
            "v1",
            "v1+study-book_placement-chest",
            "2026.12.17",
            "A-b_c+d.e",
        ] {
            assert!(check_name("snapshot", good).is_ok(), "{good}");
        }
        let long = "a".repeat(NAME_MAX_LEN + 1);
        for bad in [
            "",
            ".",
            "..",
            "../../../z",
            "/tmp/x/y",
            "a/b",
            "a\\b",
            "a\0b",
            "with space",
            "-flag",
            ".hidden",
            "naïve",
            "a%2Fb",
            long.as_str(),
        ] {
            let e = check_name("label set", bad).unwrap_err().to_string();
            assert!(e.contains("label set") && e.contains("A-Z"), "{bad}: {e}");
        }
    }

    #[test]
    fn partition_values_are_percent_decoded() {
        assert_eq!(partition_value("a%2Fb"), "a/b");
        assert_eq!(partition_value("with%20space"), "with space");
        assert_eq!(partition_value("na%C3%AFve"), "naïve");
        assert_eq!(partition_value("light"), "light");
        // Not UTF-8 once decoded: kept as stored.
        assert_eq!(partition_value("%FF"), "%FF");
    }
}
