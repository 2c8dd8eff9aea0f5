//! A frame size as a flag value: `N` (N×N) or `WxH` (`--time-limit-sizes 256,1280x720`).

use std::str::FromStr;

/// A frame size: `N` (N×N) or `WxH`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Size {
    pub width: u32,
    pub height: u32,
}

impl FromStr for Size {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Size, String> {
        let dim = |p: &str| match p.trim().parse::<u32>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(format!("'{s}' is not a size: N or WxH with positive whole numbers (256, 1280x720)")),
        };
        match s.split_once(['x', '×']) {
            Some((w, h)) => Ok(Size { width: dim(w)?, height: dim(h)? }),
            None => dim(s).map(|n| Size { width: n, height: n }),
        }
    }
}

impl std::fmt::Display for Size {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        if self.width == self.height { write!(f, "{}", self.width) } else { write!(f, "{}x{}", self.width, self.height) }
    }
}

#[cfg(test)]
mod tests {
    use super::Size;

    #[test]
    fn sizes_parse_as_n_or_w_by_h_and_bad_ones_are_named() {
        assert_eq!("256".parse::<Size>(), Ok(Size { width: 256, height: 256 }));
        assert_eq!("1280x720".parse::<Size>(), Ok(Size { width: 1280, height: 720 }));
        assert_eq!("1280×720".parse::<Size>(), Ok(Size { width: 1280, height: 720 }));
        assert_eq!(Size { width: 1280, height: 720 }.to_string(), "1280x720");
        assert_eq!(Size { width: 256, height: 256 }.to_string(), "256");
        for bad in ["0", "x720", "1280x", "12.5", "-3", "1280x0"] {
            let e = bad.parse::<Size>().unwrap_err();
            assert!(e.contains(&format!("'{bad}'")), "{bad}: {e}");
        }
    }
}
