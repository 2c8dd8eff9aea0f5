//! Frame lists and per-frame output names.
//!
//! A frame list is comma-separated items, each a frame `N`, a range `A-B` (both ends included)
//! or a stepped range `A-B:S`: `"1-48"`, `"1-48:2"`, `"1,5,9"`, `"1-10,20-30:5"`. Lists are
//! refused, with the item at fault named, when a range runs backwards, a step is 0, a frame is
//! listed twice, or the list is absurdly long ([`MAX_FRAMES`]) — before anything is rendered.
//! An output name turns its last run of `#` into the zero-padded frame number:
//! `out_####.exr` → `out_0007.exr`.

use crate::scene::AnimationInfo;
use std::path::{Path, PathBuf};

/// The highest frame number accepted (defined with the settings' limits).
pub use crate::settings::limits::MAX_FRAME;
/// The most frames one list may hold.
pub const MAX_FRAMES: usize = 10_000;

/// Frames to render, in the order given, each once.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FrameList(Vec<u32>);

impl FrameList {
    pub fn single(frame: u32) -> FrameList {
        FrameList(vec![frame])
    }

    pub fn frames(&self) -> &[u32] {
        &self.0
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Parses `"1-48"`, `"1-48:2"`, `"1,5,9"` and combinations; the error names the item.
    pub fn parse(s: &str) -> Result<FrameList, String> {
        let mut out: Vec<u32> = Vec::new();
        let mut seen = std::collections::HashSet::new();
        if s.trim().is_empty() {
            return Err("the frame list is empty (expected e.g. \"1-48\", \"1-48:2\" or \"1,5,9\")".into());
        }
        for item in s.split(',') {
            let item = item.trim();
            let bad = |msg: String| format!("frame list item '{item}': {msg}");
            let (range, step) = match item.split_once(':') {
                Some((r, st)) => {
                    let step = number(st).map_err(|e| bad(format!("step {e}")))?;
                    if step == 0 {
                        return Err(bad("the step must be at least 1".into()));
                    }
                    (r, step)
                }
                None => (item, 1),
            };
            let (a, b) = match range.split_once('-') {
                Some((a, b)) => (number(a).map_err(|e| bad(format!("start {e}")))?, number(b).map_err(|e| bad(format!("end {e}")))?),
                None => {
                    let n = number(range).map_err(&bad)?;
                    if step != 1 {
                        return Err(bad("a step needs a range, as in 1-48:2".into()));
                    }
                    (n, n)
                }
            };
            if a > b {
                return Err(bad(format!("the range runs backwards ({a} is after {b})")));
            }
            if b > MAX_FRAME {
                return Err(bad(format!("frame {b} exceeds {MAX_FRAME}")));
            }
            // Counted before expanding, so "1-10000000" is refused without allocating it.
            let count = ((b - a) / step) as usize + 1;
            if out.len() + count > MAX_FRAMES {
                return Err(bad(format!("{} frames in all; at most {MAX_FRAMES} may be rendered at once", out.len() + count)));
            }
            for f in (a..=b).step_by(step as usize) {
                if !seen.insert(f) {
                    return Err(bad(format!("frame {f} is listed twice")));
                }
                out.push(f);
            }
        }
        Ok(FrameList(out))
    }

    /// Refuses frames past the end of the scene's animation, or any frame of a still scene.
    pub fn check_animation(&self, info: Option<&AnimationInfo>) -> Result<(), String> {
        let Some(info) = info else {
            return Err(format!("{} frame(s) requested, but the scene has no animation", self.len()));
        };
        match self.0.iter().max() {
            Some(&f) => info.check_frame(f),
            None => Ok(()),
        }
    }
}

impl std::str::FromStr for FrameList {
    type Err = String;
    fn from_str(s: &str) -> Result<FrameList, String> {
        FrameList::parse(s)
    }
}

fn number(s: &str) -> Result<u32, String> {
    let s = s.trim();
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return Err(format!("'{s}' is not a frame number (a non-negative integer)"));
    }
    s.parse::<u32>().map_err(|_| format!("{s} is too large (at most {MAX_FRAME})"))
}

/// Whether the file name of `pattern` holds a `#` run to number frames with.
pub fn has_frame_pattern(pattern: &Path) -> bool {
    pattern.file_name().is_some_and(|n| n.to_string_lossy().contains('#'))
}

/// `pattern` with the last run of `#` in its file name replaced by `frame`, zero-padded to the
/// run's length (a longer number is written whole): `out_####.exr`, 7 → `out_0007.exr`. A name
/// without `#` comes back unchanged.
pub fn frame_path(pattern: &Path, frame: u32) -> PathBuf {
    let Some(name) = pattern.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return pattern.to_path_buf();
    };
    let Some(end) = name.rfind('#') else {
        return pattern.to_path_buf();
    };
    let start = name[..end].rfind(|c| c != '#').map_or(0, |i| i + 1);
    let width = end + 1 - start;
    let numbered = format!("{}{frame:0width$}{}", &name[..start], &name[end + 1..]);
    pattern.with_file_name(numbered)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Vec<u32> {
        FrameList::parse(s).unwrap_or_else(|e| panic!("{s}: {e}")).0
    }

    fn refuse(s: &str, expect: &[&str]) {
        let e = FrameList::parse(s).unwrap_err();
        for x in expect {
            assert!(e.contains(x), "{s}: '{e}' should mention '{x}'");
        }
    }

    #[test]
    fn ranges_steps_and_lists() {
        assert_eq!(parse("1-48").len(), 48);
        assert_eq!(parse("1-48")[47], 48);
        assert_eq!(parse("1-10:3"), vec![1, 4, 7, 10]);
        assert_eq!(parse("1-48:2").len(), 24);
        assert_eq!(parse("1,5,9"), vec![1, 5, 9]);
        assert_eq!(parse(" 0 , 3-4 "), vec![0, 3, 4]);
        assert_eq!(parse("7"), vec![7]);
        assert_eq!(parse("2-2"), vec![2]);
    }

    #[test]
    fn absurd_lists_are_refused_naming_the_item() {
        refuse("1-10000000", &["'1-10000000'", "exceeds"]);
        refuse("1-999999", &["999999 frames", "at most 10000"]);
        refuse("5-1", &["'5-1'", "backwards"]);
        refuse("0:0", &["'0:0'", "step must be at least 1"]);
        refuse("1-9:0", &["step must be at least 1"]);
        refuse("3:2", &["a step needs a range"]);
        refuse("1-5,4", &["frame 4 is listed twice"]);
        refuse("", &["empty"]);
        refuse("1,,2", &["not a frame number"]);
        refuse("-3", &["start", "not a frame number"]);
        refuse("a-b", &["'a'"]);
        refuse("99999999999", &["too large"]);
    }

    #[test]
    fn frames_past_the_animation_are_refused() {
        let info = AnimationInfo { fps: 24.0, duration: 2.0, last_frame: 48, channels: 2, time: None };
        assert!(parse_list("0-48").check_animation(Some(&info)).is_ok());
        let e = parse_list("40-50").check_animation(Some(&info)).unwrap_err();
        assert!(e.contains("frame 50") && e.contains("last frame is 48"), "{e}");
        let e = parse_list("1").check_animation(None).unwrap_err();
        assert!(e.contains("no animation"), "{e}");
    }

    fn parse_list(s: &str) -> FrameList {
        FrameList::parse(s).unwrap()
    }

    #[test]
    fn output_names_pad_the_frame_number() {
        assert_eq!(frame_path(Path::new("out_####.exr"), 7), PathBuf::from("out_0007.exr"));
        assert_eq!(frame_path(Path::new("dir/f#.exr"), 12), PathBuf::from("dir/f12.exr"));
        assert_eq!(frame_path(Path::new("##_a_###.exr"), 5), PathBuf::from("##_a_005.exr"));
        assert_eq!(frame_path(Path::new("#"), 3), PathBuf::from("3"));
        assert_eq!(frame_path(Path::new("still.exr"), 3), PathBuf::from("still.exr"));
        // The directory's #s are not the file's.
        assert_eq!(frame_path(Path::new("r#n/still.exr"), 3), PathBuf::from("r#n/still.exr"));
        assert!(has_frame_pattern(Path::new("a/out_##.exr")) && !has_frame_pattern(Path::new("a#/out.exr")));
    }
}
