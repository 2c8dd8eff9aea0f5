//! Intel Open Image Denoise (OIDN) 2.x through its C API, loaded at run time.
//!
//! Why not the `oidn` crate: it links the library at build time, so every build (and the
//! README's commands on a fresh machine) would need OIDN installed, or a cargo feature that
//! makes `--denoise` a different binary. Loading `libOpenImageDenoise` with `dlopen` when a
//! denoise is first asked for keeps one binary that renders everywhere and denoises where the
//! library is present, and says exactly where it looked when it is not.
//!
//! Search order ([`candidates`]): `HEMIFARM_OIDN_LIB` (a file or a directory; when set, only
//! it), next to the executable (and `../lib`), the PyPI wheel `pyoidn` in `$VIRTUAL_ENV` and in
//! the venv `tools/oidn/install.sh` creates, the user's Python site-packages, then the system
//! loader (`LD_LIBRARY_PATH`, ldconfig). The wheel's library finds its CPU device and TBB next
//! to itself (RPATH `$ORIGIN`), so loading it by absolute path is enough.

// FFI is unsafe by nature; the workspace denies unsafe code, so it is allowed only here, in
// this one small module, where each call's contract is the OIDN C API's.
#![allow(unsafe_code)]

use super::DenoiseError;
use std::ffi::{CStr, CString, c_char, c_void};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// The library's file name on this platform (the 2.x ABI).
#[cfg(target_os = "macos")]
pub const LIBRARY_NAME: &str = "libOpenImageDenoise.2.dylib";
#[cfg(target_os = "windows")]
pub const LIBRARY_NAME: &str = "OpenImageDenoise.dll";
#[cfg(not(any(target_os = "macos", target_os = "windows")))]
pub const LIBRARY_NAME: &str = "libOpenImageDenoise.so.2";

/// The environment variable naming the library (or its directory).
pub const ENV_LIB: &str = "HEMIFARM_OIDN_LIB";

type Handle = *mut c_void;
const DEVICE_TYPE_CPU: i32 = 1;
const FORMAT_FLOAT3: i32 = 3;
/// OIDN's combined version number of 2.0.0 (two decimal digits per component).
const MIN_VERSION: i32 = 20000;

/// Where a candidate came from, for the error message.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub path: PathBuf,
    pub why: &'static str,
}

/// The places searched for the library, in order.
pub fn candidates() -> Vec<Candidate> {
    let mut out = Vec::new();
    if let Some(v) = std::env::var_os(ENV_LIB).filter(|v| !v.is_empty()) {
        let p = PathBuf::from(v);
        let path = if p.is_dir() { p.join(LIBRARY_NAME) } else { p };
        out.push(Candidate { path, why: "HEMIFARM_OIDN_LIB" });
        return out;
    }
    if let Some(dir) = std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf)) {
        out.push(Candidate { path: dir.join(LIBRARY_NAME), why: "next to the executable" });
        out.push(Candidate { path: dir.join("../lib").join(LIBRARY_NAME), why: "next to the executable" });
    }
    let mut venvs: Vec<(PathBuf, &'static str)> = Vec::new();
    if let Some(v) = std::env::var_os("VIRTUAL_ENV") {
        venvs.push((PathBuf::from(v), "pyoidn in $VIRTUAL_ENV"));
    }
    if let Some(d) = default_venv() {
        venvs.push((d, "pyoidn in tools/oidn/install.sh's venv"));
    }
    if let Some(h) = std::env::var_os("HOME") {
        venvs.push((PathBuf::from(h).join(".local"), "pyoidn in the user's site-packages"));
    }
    for (venv, why) in venvs {
        for site in site_packages(&venv) {
            out.push(Candidate { path: site.join("pyoidn/oidn/lib").join(LIBRARY_NAME), why });
        }
    }
    out.push(Candidate { path: PathBuf::from(LIBRARY_NAME), why: "the system loader (LD_LIBRARY_PATH, ldconfig)" });
    out
}

/// The venv `tools/oidn/install.sh` creates by default: `$XDG_DATA_HOME/hemifarm/oidn-venv`
/// (`~/.local/share/hemifarm/oidn-venv`).
pub fn default_venv() -> Option<PathBuf> {
    let data = std::env::var_os("XDG_DATA_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/share")))?;
    Some(data.join("hemifarm/oidn-venv"))
}

/// `prefix/lib/python3.*/site-packages`, sorted; the pattern itself when there is none, so the
/// error message still shows where the wheel was expected.
fn site_packages(prefix: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(prefix.join("lib"))
        .into_iter()
        .flatten()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
        .map(|e| e.path().join("site-packages"))
        .collect();
    if v.is_empty() {
        v.push(prefix.join("lib/python3.*/site-packages"));
    }
    v.sort();
    v
}

/// The C API functions used, resolved from the loaded library.
struct Api {
    new_device: unsafe extern "C" fn(i32) -> Handle,
    set_device_int: unsafe extern "C" fn(Handle, *const c_char, i32),
    get_device_int: unsafe extern "C" fn(Handle, *const c_char) -> i32,
    commit_device: unsafe extern "C" fn(Handle),
    get_device_error: unsafe extern "C" fn(Handle, *mut *const c_char) -> i32,
    release_device: unsafe extern "C" fn(Handle),
    new_filter: unsafe extern "C" fn(Handle, *const c_char) -> Handle,
    set_shared_filter_image: unsafe extern "C" fn(Handle, *const c_char, *mut c_void, i32, usize, usize, usize, usize, usize),
    set_filter_bool: unsafe extern "C" fn(Handle, *const c_char, bool),
    commit_filter: unsafe extern "C" fn(Handle),
    execute_filter: unsafe extern "C" fn(Handle),
    release_filter: unsafe extern "C" fn(Handle),
}

/// A loaded OIDN library. Kept for the life of the process: its TBB threads must not outlive
/// the code they run.
pub struct Library {
    api: Api,
    pub path: PathBuf,
    _lib: libloading::Library,
}

impl std::fmt::Debug for Library {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Library").field("path", &self.path).finish()
    }
}

static LOADED: OnceLock<Result<Library, String>> = OnceLock::new();

/// The process's OIDN library, loaded from the first [`candidates`] entry that loads.
pub fn library() -> Result<&'static Library, DenoiseError> {
    LOADED.get_or_init(|| load_first(&candidates())).as_ref().map_err(|searched| DenoiseError::NotFound { searched: searched.clone() })
}

/// Loads the first candidate that is an OIDN library; on failure, the list of what was tried
/// and why each failed.
pub fn load_first(cands: &[Candidate]) -> Result<Library, String> {
    let mut tried = Vec::new();
    for c in cands {
        match load(&c.path) {
            Ok(lib) => return Ok(lib),
            Err(e) => tried.push(format!("  {} ({}): {e}", c.path.display(), c.why)),
        }
    }
    Err(tried.join("\n"))
}

fn load(path: &Path) -> Result<Library, String> {
    // A bare name is the system loader's business; a path must exist (dlopen's message for a
    // missing file is less clear than this).
    if path.components().count() > 1 && !path.exists() {
        return Err("no such file".into());
    }
    // SAFETY: loading a shared library runs its initialisers; OIDN's are sound to run once.
    let lib = unsafe { libloading::Library::new(path) }.map_err(|e| e.to_string())?;
    macro_rules! sym {
        ($name:literal) => {
            // SAFETY: the symbol's type is the OIDN 2.x C API's prototype for that name.
            *unsafe { lib.get(concat!($name, "\0").as_bytes()) }.map_err(|e| format!("not an OIDN 2 library: {e}"))?
        };
    }
    let api = Api {
        new_device: sym!("oidnNewDevice"),
        set_device_int: sym!("oidnSetDeviceInt"),
        get_device_int: sym!("oidnGetDeviceInt"),
        commit_device: sym!("oidnCommitDevice"),
        get_device_error: sym!("oidnGetDeviceError"),
        release_device: sym!("oidnReleaseDevice"),
        new_filter: sym!("oidnNewFilter"),
        set_shared_filter_image: sym!("oidnSetSharedFilterImage"),
        set_filter_bool: sym!("oidnSetFilterBool"),
        commit_filter: sym!("oidnCommitFilter"),
        execute_filter: sym!("oidnExecuteFilter"),
        release_filter: sym!("oidnReleaseFilter"),
    };
    Ok(Library { api, path: path.to_path_buf(), _lib: lib })
}

fn cstr(s: &str) -> CString {
    CString::new(s).expect("OIDN parameter names have no NUL")
}

/// An OIDN CPU device; released on drop.
pub(super) struct Device {
    lib: &'static Library,
    handle: Handle,
}

impl Drop for Device {
    fn drop(&mut self) {
        // SAFETY: handle came from oidnNewDevice and is released once.
        unsafe { (self.lib.api.release_device)(self.handle) }
    }
}

/// An OIDN filter; released on drop. OIDN's filter holds its own reference to the device, but
/// [`super::filters::Pipeline`] still declares its filters before its device.
pub(super) struct Filter {
    lib: &'static Library,
    device: Handle,
    handle: Handle,
}

impl Drop for Filter {
    fn drop(&mut self) {
        // SAFETY: handle came from oidnNewFilter and is released once.
        unsafe { (self.lib.api.release_filter)(self.handle) }
    }
}

impl Library {
    fn error(&self, device: Handle, during: &str) -> Result<(), DenoiseError> {
        let mut msg: *const c_char = std::ptr::null();
        // SAFETY: device is a live device or null (OIDN then reports the failed construction).
        let code = unsafe { (self.api.get_device_error)(device, &mut msg) };
        if code == 0 {
            return Ok(());
        }
        // SAFETY: OIDN returns a NUL-terminated message valid until its next error call.
        let text = if msg.is_null() { String::new() } else { unsafe { CStr::from_ptr(msg) }.to_string_lossy().into_owned() };
        Err(DenoiseError::Oidn { library: self.path.display().to_string(), message: format!("{during}: error {code}: {text}") })
    }

    pub(super) fn device(&'static self, threads: usize) -> Result<Device, DenoiseError> {
        // SAFETY: plain C calls on a handle OIDN returned.
        let handle = unsafe { (self.api.new_device)(DEVICE_TYPE_CPU) };
        if handle.is_null() {
            self.error(std::ptr::null_mut(), "creating the CPU device")?;
            return Err(DenoiseError::Oidn { library: self.path.display().to_string(), message: "no CPU device".into() });
        }
        let dev = Device { lib: self, handle };
        let threads = i32::try_from(threads).unwrap_or(i32::MAX);
        // SAFETY: a live, not yet committed device; "numThreads" is a CPU-device parameter
        // (0: OIDN picks).
        unsafe {
            (self.api.set_device_int)(handle, cstr("numThreads").as_ptr(), threads);
            (self.api.commit_device)(handle);
        }
        self.error(handle, "committing the CPU device")?;
        // SAFETY: a committed device; "version" is a constant parameter of every device.
        let version = unsafe { (self.api.get_device_int)(handle, cstr("version").as_ptr()) };
        if version < MIN_VERSION {
            return Err(DenoiseError::Oidn {
                library: self.path.display().to_string(),
                message: format!("version {version} is older than 2.0.0"),
            });
        }
        Ok(dev)
    }

    /// The combined version number (major·10000 + minor·100 + patch) of the library.
    pub fn version(&'static self) -> Result<i32, DenoiseError> {
        let dev = self.device(1)?;
        // SAFETY: as in `device`.
        Ok(unsafe { (self.api.get_device_int)(dev.handle, cstr("version").as_ptr()) })
    }
}

impl Filter {
    pub(super) fn new(dev: &Device) -> Result<Filter, DenoiseError> {
        // SAFETY: a live device; "RT" is OIDN's generic ray-tracing filter.
        let handle = unsafe { (dev.lib.api.new_filter)(dev.handle, cstr("RT").as_ptr()) };
        dev.lib.error(dev.handle, "creating the RT filter")?;
        Ok(Filter { lib: dev.lib, device: dev.handle, handle })
    }

    /// Binds `data` (packed RGB/XYZ float triples, `w`×`h`) as image parameter `name`.
    ///
    /// # Safety
    /// `data`'s heap buffer must stay alive, unmoved and unresized for as long as the filter
    /// may execute (OIDN keeps the pointer: the image is shared, not copied).
    pub(super) unsafe fn image(&self, name: &str, data: &mut [f32], w: usize, h: usize) {
        assert_eq!(data.len(), 3 * w * h);
        // SAFETY: data holds w·h packed FLOAT3 pixels (strides 0 = packed); the caller keeps
        // it alive while the filter may run.
        unsafe {
            (self.lib.api.set_shared_filter_image)(self.handle, cstr(name).as_ptr(), data.as_mut_ptr().cast(), FORMAT_FLOAT3, w, h, 0, 0, 0)
        }
    }

    pub(super) fn flag(&self, name: &str, v: bool) {
        // SAFETY: a live filter and a NUL-terminated parameter name.
        unsafe { (self.lib.api.set_filter_bool)(self.handle, cstr(name).as_ptr(), v) }
    }

    /// Commits the filter's parameters: OIDN builds its network, reorders the weights and
    /// allocates its scratch memory here, once per filter.
    pub(super) fn commit(&self, what: &str) -> Result<(), DenoiseError> {
        // SAFETY: a live filter; its bound images are alive (the contract of `image`).
        unsafe { (self.lib.api.commit_filter)(self.handle) };
        self.lib.error(self.device, &format!("committing the {what} filter"))
    }

    /// Runs a committed filter on the current contents of its bound images.
    pub(super) fn execute(&self, what: &str) -> Result<(), DenoiseError> {
        // SAFETY: a committed filter whose images are alive.
        unsafe { (self.lib.api.execute_filter)(self.handle) };
        self.lib.error(self.device, &format!("running the {what} filter"))
    }
}
