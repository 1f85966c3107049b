//! Frame files in the order a person numbers them: `2.png` before `10.png` (digit runs compare
//! as numbers), whether or not the names are zero-padded.

use std::cmp::Ordering;
use std::path::Path;

/// Compares two names with their runs of digits as numbers (then, on a tie such as `01` and
/// `1`, as text, so that the order is total).
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    while let (Some(&p), Some(&q)) = (x.first(), y.first()) {
        if p.is_ascii_digit() && q.is_ascii_digit() {
            let (dx, rx) = split_digits(x);
            let (dy, ry) = split_digits(y);
            // Leading zeros do not change the number; more digits left is larger.
            let (nx, ny) = (trim_zeros(dx), trim_zeros(dy));
            let o = nx.len().cmp(&ny.len()).then_with(|| nx.cmp(ny));
            if o != Ordering::Equal {
                return o;
            }
            (x, y) = (rx, ry);
        } else {
            if p != q {
                return p.cmp(&q);
            }
            (x, y) = (&x[1..], &y[1..]);
        }
    }
    x.len().cmp(&y.len()).then_with(|| a.cmp(b))
}

/// Paths by their file names in [`natural_cmp`] order (the whole path on equal names).
pub fn natural_path_cmp(a: &Path, b: &Path) -> Ordering {
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    natural_cmp(&name(a), &name(b)).then_with(|| a.cmp(b))
}

fn split_digits(s: &[u8]) -> (&[u8], &[u8]) {
    let n = s.iter().take_while(|b| b.is_ascii_digit()).count();
    s.split_at(n)
}

fn trim_zeros(d: &[u8]) -> &[u8] {
    let z = d.iter().take_while(|&&b| b == b'0').count();
    &d[z..]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_sort_as_numbers() {
        let mut v = vec!["10.png", "2.png", "1.png", "frame_100.jpg", "frame_20.jpg", "002.png", "a.png"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["1.png", "002.png", "2.png", "10.png", "a.png", "frame_20.jpg", "frame_100.jpg"]);
        assert_eq!(natural_cmp("x", "x"), Ordering::Equal);
        assert_ne!(natural_cmp("01", "1"), Ordering::Equal, "a total order");
        // Digit runs longer than any integer type still compare.
        assert_eq!(natural_cmp("99999999999999999999999", "100000000000000000000000"), Ordering::Less);
    }
}
