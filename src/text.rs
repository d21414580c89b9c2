//! Numbers written for people: in labels, legends and member names, by every layer.

/// A number for a title or a label: at most 4 significant digits, no trailing zeros.
pub fn short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return x.to_string();
    }
    let decimals = (3 - x.abs().log10().floor() as i32).clamp(0, 8) as usize;
    let s = format!("{x:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// `s` cut to at most `max` characters for a message that echoes it (an ellipsis and the full
/// length where cut).
pub fn cut(s: &str, max: usize) -> String {
    let n = s.chars().count();
    if n <= max {
        return s.to_string();
    }
    let head: String = s.chars().take(max).collect();
    format!("{head}… ({n} characters)")
}

/// A number for a message: at most 6 significant digits, in exponent form outside
/// `[1e-4, 1e6)` (`1e-300`, not 300 digits).
pub fn sig6(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return x.to_string();
    }
    let a = x.abs();
    if (1e-4..1e6).contains(&a) {
        let decimals = (5 - a.log10().floor() as i32).clamp(0, 9) as usize;
        let s = format!("{x:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        let s = format!("{x:.5e}");
        let (mantissa, exponent) = s.split_once('e').unwrap_or((&s, "0"));
        let mantissa = if mantissa.contains('.') {
            mantissa.trim_end_matches('0').trim_end_matches('.')
        } else {
            mantissa
        };
        format!("{mantissa}e{exponent}")
    }
}

/// A value echoed in a message: every free-standing number longer than 8 characters written
/// by [`sig6`] (a number inside a word or a path stays), and the whole cut to 200 characters.
pub fn tidy_value(s: &str) -> String {
    let chars: Vec<char> = s.chars().collect();
    let numeric = |c: char| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '+' | '-');
    let word = |c: char| c.is_alphanumeric() || matches!(c, '/' | '_' | '\\' | ':');
    let mut out = String::with_capacity(s.len());
    let mut k = 0;
    while k < chars.len() {
        let starts = chars[k].is_ascii_digit()
            || (matches!(chars[k], '-' | '.')
                && chars
                    .get(k + 1)
                    .is_some_and(|c| c.is_ascii_digit() || *c == '.'));
        // Not inside a word, a path or a hyphenated name (`run-123456789`).
        let inside = k > 0
            && (word(chars[k - 1])
                || chars[k - 1] == '.'
                || (chars[k - 1] == '-' && k > 1 && word(chars[k - 2])));
        if starts && !inside {
            let mut end = k + 1;
            while end < chars.len() && numeric(chars[end]) {
                end += 1;
            }
            let run: String = chars[k..end].iter().collect();
            let free = end == chars.len() || !word(chars[end]);
            match run.parse::<f64>() {
                Ok(x) if free && run.len() > 8 => out.push_str(&sig6(x)),
                _ => out.push_str(&run),
            }
            k = end;
        } else {
            out.push(chars[k]);
            k += 1;
        }
    }
    cut(&out, 200)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_in_messages_keep_six_digits_and_paths_stay() {
        assert_eq!(sig6(1e-300), "1e-300");
        assert_eq!(sig6(0.1 + 0.2), "0.3");
        assert_eq!(sig6(1234567.0), "1.23457e6");
        assert_eq!(sig6(-0.024543693), "-0.0245437");
        assert_eq!(sig6(15.0), "15");
        let tiny = format!("{}", 1e-300);
        assert!(tiny.len() > 300);
        assert_eq!(tidy_value(&tiny), "1e-300");
        assert_eq!(tidy_value(&format!("[{}, 2]", 1e300)), "[1e300, 2]");
        assert_eq!(tidy_value("0.02 s"), "0.02 s");
        assert_eq!(
            tidy_value("/tmp/run123456789/x.csv"),
            "/tmp/run123456789/x.csv"
        );
        assert_eq!(tidy_value("run-123456789"), "run-123456789");
        assert!(tidy_value(&"x".repeat(60_000)).chars().count() < 260);
    }
}
