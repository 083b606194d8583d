//! The journal's clock and the times its queries take: unix milliseconds, or UTC in RFC 3339 form.

/// The current unix time in ms.
pub(super) fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as i64)
        .unwrap_or(0)
}

/// Days in month `mo` (1–12) of year `y` (proleptic Gregorian).
fn days_in_month(y: i64, mo: i64) -> i64 {
    match mo {
        2 if y % 4 == 0 && (y % 100 != 0 || y % 400 == 0) => 29,
        2 => 28,
        4 | 6 | 9 | 11 => 30,
        _ => 31,
    }
}

/// Unix ms from `1734444180000` or RFC 3339 in UTC: `2026-12-17T14:03:00Z`, `…:00.250Z`, `…+00:00`
/// (`t` and `z` too; a leap second `:60` is the next second, as unix time counts it). `None` for
/// anything else: another offset, a date that does not exist (2026-02-30), a year outside 0000–9999,
/// fields not of their fixed width, a fraction that is not digits.
pub fn parse_time_ms(s: &str) -> Option<i64> {
    let s = s.trim();
    if let Ok(v) = s.parse::<i64>() {
        return Some(v);
    }
    let s = s.strip_suffix(['Z', 'z']).or_else(|| s.strip_suffix("+00:00"))?;
    let (date, time) = s.split_once(['T', 't'])?;
    let (hms, frac) = match time.split_once('.') {
        Some((_, "")) => return None,
        Some(parts) => parts,
        None => (time, ""),
    };
    let digits = |p: &str| p.bytes().all(|b| b.is_ascii_digit());
    let fields = |text: &str, sep: char, widths: &[usize]| -> Option<Vec<i64>> {
        let parts: Vec<&str> = text.split(sep).collect();
        if parts.len() != widths.len() {
            return None;
        }
        parts
            .iter()
            .zip(widths)
            .map(|(p, &w)| {
                if p.len() == w && digits(p) {
                    p.parse().ok()
                } else {
                    None
                }
            })
            .collect()
    };
    let (d, t) = (fields(date, '-', &[4, 2, 2])?, fields(hms, ':', &[2, 2, 2])?);
    let (&[y, mo, da], &[h, mi, se]) = (d.as_slice(), t.as_slice()) else {
        return None;
    };
    if !((1..=12).contains(&mo) && (1..=days_in_month(y, mo)).contains(&da) && h < 24 && mi < 60 && se <= 60)
    {
        return None;
    }
    if !(frac.len() <= 9 && digits(frac)) {
        return None;
    }
    // Milliseconds: the fraction's first three digits (finer ones are dropped, not rounded).
    let ms = frac
        .bytes()
        .chain(*b"000")
        .take(3)
        .fold(0, |a, b| a * 10 + i64::from(b - b'0'));
    // Days from the civil date (Howard Hinnant's algorithm); years 0–9999 keep every product in range.
    let (y2, m2) = if mo <= 2 { (y - 1, mo + 9) } else { (y, mo - 3) };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let doy = (153 * m2 + 2) / 5 + da - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(((days * 24 + h) * 60 + mi) * 60_000 + se * 1000 + ms)
}
