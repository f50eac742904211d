//! The one safe wrapper over MuJoCo 2.2.2's simulation: every `unsafe` block of this crate is
//! here. ([`Model::as_raw`] and [`Data::as_raw`] hand the raw pointers to `pofd-render`,
//! which draws a state through MuJoCo's renderer.)
//!
//! A [`Model`] is loaded from MJCF (a file, or a string through MuJoCo's virtual file
//! system) with MuJoCo's own error text surfaced; a [`Data`] owns one simulation state of a
//! model. Field accessors return slices sized from the model, so no caller can index past
//! an array (the bug of `mujoco-rust`, which sized `xpos` by geoms).
//!
//! MuJoCo reports problems through two global callbacks. Warnings (unstable simulation, bad
//! qacc, ...) are captured per thread instead of printed, and [`Data::take_warning`] hands
//! them to the env, which truncates the episode. Fatal errors (out of arena memory) have no
//! safe way back into Rust, so they print MuJoCo's message and abort, instead of MuJoCo's
//! default of waiting for Enter on stdin.

use std::cell::RefCell;
use std::ffi::{CStr, CString, c_char, c_int};
use std::path::Path;
use std::ptr::NonNull;
use std::sync::{Arc, Mutex, Once};

use pofd_core::SimWarning;
use pofd_mujoco_sys as sys;

use crate::Error;

const WARNING_KINDS: [&str; sys::mjtWarning__mjNWARNING as usize] = [
    "near-singular inertia matrix",
    "too many contacts",
    "too many constraints",
    "too many visual geoms",
    "bad qpos",
    "bad qvel",
    "bad qacc",
    "bad ctrl",
];

/// Which MuJoCo this process runs on: its version string and the file the dynamic loader
/// mapped (`/proc/self/maps`; Debian's libmujoco-dev or the PyPI wheel's library, whichever
/// `LD_LIBRARY_PATH` and the loader found first). Benchmarks print it beside their numbers.
pub fn library() -> String {
    // SAFETY: mj_versionString returns a pointer to a static, NUL-terminated string.
    let version = unsafe { CStr::from_ptr(sys::mj_versionString()) }
        .to_string_lossy()
        .into_owned();
    let maps = std::fs::read_to_string("/proc/self/maps").unwrap_or_default();
    let file = maps
        .lines()
        .filter_map(|line| line.split_whitespace().nth(5))
        .find(|path| path.contains("libmujoco"))
        .unwrap_or("(file not found in /proc/self/maps)");
    format!("MuJoCo {version}, {file}")
}

thread_local! {
    /// The text of the last warning MuJoCo raised on this thread (MuJoCo calls the warning
    /// handler on the thread that runs the step).
    static LAST_WARNING: RefCell<String> = const { RefCell::new(String::new()) };
}

extern "C" fn on_warning(msg: *const c_char) {
    // SAFETY: MuJoCo passes a NUL-terminated message that lives for the call.
    let text = unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    LAST_WARNING.with(|w| *w.borrow_mut() = text);
}

extern "C" fn on_error(msg: *const c_char) {
    // SAFETY: as above.
    let text = unsafe { CStr::from_ptr(msg) }.to_string_lossy();
    eprintln!("pofd: MuJoCo fatal error: {text}");
    std::process::abort();
}

/// Checks the library version and installs the handlers, once per process.
fn init() -> Result<(), Error> {
    static INIT: Once = Once::new();
    INIT.call_once(|| {
        // SAFETY: the handlers are plain function pointers that MuJoCo reads when it raises a
        // warning or error; writing them once before any model exists races with nothing.
        unsafe {
            sys::mju_user_warning = Some(on_warning);
            sys::mju_user_error = Some(on_error);
        }
    });
    // SAFETY: mj_version has no preconditions.
    let version = unsafe { sys::mj_version() };
    if version != sys::EXPECTED_VERSION {
        return Err(Error::MujocoVersion {
            found: version,
            expected: sys::EXPECTED_VERSION,
        });
    }
    Ok(())
}

/// MuJoCo's model compiler swaps global handlers while it runs, so loads are serialised.
static LOAD_LOCK: Mutex<()> = Mutex::new(());

/// An object kind for name lookups.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjKind {
    Body,
    Joint,
    Actuator,
    Site,
}

impl ObjKind {
    fn raw(self) -> c_int {
        (match self {
            ObjKind::Body => sys::mjtObj__mjOBJ_BODY,
            ObjKind::Joint => sys::mjtObj__mjOBJ_JOINT,
            ObjKind::Actuator => sys::mjtObj__mjOBJ_ACTUATOR,
            ObjKind::Site => sys::mjtObj__mjOBJ_SITE,
        }) as c_int
    }
}

/// A compiled MuJoCo model. Read-only after loading, so it is shared between envs by `Arc`.
pub struct Model {
    ptr: NonNull<sys::mjModel>,
}

// SAFETY: the model is never written after mj_loadXML returns; MuJoCo only reads it during
// simulation, from any thread.
unsafe impl Send for Model {}
// SAFETY: as above: all access is reads.
unsafe impl Sync for Model {}

impl Model {
    /// Loads an MJCF file.
    pub fn from_xml_file(path: &Path) -> Result<Arc<Model>, Error> {
        let c_path =
            CString::new(path.to_string_lossy().as_bytes()).map_err(|_| Error::ModelLoad {
                name: path.display().to_string(),
                message: "path contains a NUL byte".into(),
            })?;
        Self::load(&path.display().to_string(), &c_path, None)
    }

    /// Loads MJCF text (the models embedded in the binary) through MuJoCo's in-memory VFS.
    /// `name` is the file name shown in errors; it must end in `.xml`.
    pub fn from_xml_str(name: &str, xml: &str) -> Result<Arc<Model>, Error> {
        let c_name = CString::new(name).map_err(|_| Error::ModelLoad {
            name: name.into(),
            message: "name contains a NUL byte".into(),
        })?;
        Self::load(name, &c_name, Some(xml.as_bytes()))
    }

    fn load(name: &str, c_name: &CStr, text: Option<&[u8]>) -> Result<Arc<Model>, Error> {
        init()?;
        let _guard = LOAD_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let mut error = [0 as c_char; 1000];
        // mjVFS is ~2 MB of fixed arrays: allocate it on the heap, never on the stack.
        // SAFETY: all-zero bytes are a valid mjVFS (counts, chars, null pointers), and are
        // exactly what mj_defaultVFS sets.
        let mut vfs: Box<sys::mjVFS> = unsafe { Box::new_zeroed().assume_init() };
        let vfs_ptr: *const sys::mjVFS = match text {
            None => std::ptr::null(),
            Some(bytes) => {
                let size = c_int::try_from(bytes.len()).map_err(|_| Error::ModelLoad {
                    name: name.into(),
                    message: "model text over 2 GiB".into(),
                })?;
                // SAFETY: vfs is a valid, empty VFS; mj_makeEmptyFileVFS allocates `size`
                // bytes for the file (mju_malloc) and we fill exactly that many; the
                // pointer it stores is released by mj_deleteVFS below.
                unsafe {
                    sys::mj_defaultVFS(&mut *vfs);
                    if sys::mj_makeEmptyFileVFS(&mut *vfs, c_name.as_ptr(), size) != 0 {
                        return Err(Error::ModelLoad {
                            name: name.into(),
                            message: "MuJoCo's virtual file system refused the file".into(),
                        });
                    }
                    let idx = sys::mj_findFileVFS(&*vfs, c_name.as_ptr());
                    let dst = vfs.filedata[idx as usize] as *mut u8;
                    std::ptr::copy_nonoverlapping(bytes.as_ptr(), dst, bytes.len());
                }
                &*vfs
            }
        };
        // SAFETY: c_name is NUL-terminated, vfs_ptr is null or a valid VFS holding the file,
        // and error is a writable buffer of the length we pass.
        let raw = unsafe {
            sys::mj_loadXML(
                c_name.as_ptr(),
                vfs_ptr,
                error.as_mut_ptr(),
                error.len() as c_int,
            )
        };
        if text.is_some() {
            // SAFETY: releases the file buffer allocated by mj_makeEmptyFileVFS; the compiled
            // model does not refer to it.
            unsafe { sys::mj_deleteVFS(&mut *vfs) };
        }
        match NonNull::new(raw) {
            Some(ptr) => Ok(Arc::new(Model { ptr })),
            None => {
                // SAFETY: MuJoCo NUL-terminates the message it writes into `error`.
                let message = unsafe { CStr::from_ptr(error.as_ptr()) }
                    .to_string_lossy()
                    .trim()
                    .to_string();
                Err(Error::ModelLoad {
                    name: name.into(),
                    message: if message.is_empty() {
                        "MuJoCo gave no reason".into()
                    } else {
                        message
                    },
                })
            }
        }
    }

    fn raw(&self) -> &sys::mjModel {
        // SAFETY: ptr came from a successful mj_loadXML and lives until drop.
        unsafe { self.ptr.as_ref() }
    }

    /// A model array of `n` mjtNum, as a slice.
    fn array(&self, ptr: *const f64, n: usize) -> &[f64] {
        if n == 0 {
            return &[];
        }
        // SAFETY: MuJoCo allocates every model array with the size given by the model's
        // counts, which is how the callers compute `n`; it lives as long as the model.
        unsafe { std::slice::from_raw_parts(ptr, n) }
    }

    /// The raw model, for MuJoCo's renderer (its C API takes `*mut` where it only reads).
    /// Writing through it is the caller's `unsafe` to justify: the model is shared.
    pub fn as_raw(&self) -> *mut sys::mjModel {
        self.ptr.as_ptr()
    }

    pub fn nq(&self) -> usize {
        self.raw().nq as usize
    }
    pub fn nv(&self) -> usize {
        self.raw().nv as usize
    }
    pub fn nu(&self) -> usize {
        self.raw().nu as usize
    }
    pub fn nbody(&self) -> usize {
        self.raw().nbody as usize
    }
    pub fn nsite(&self) -> usize {
        self.raw().nsite as usize
    }
    pub fn timestep(&self) -> f64 {
        self.raw().opt.timestep
    }
    /// 0 Euler, 1 RK4 (MuJoCo's mjtIntegrator).
    pub fn integrator(&self) -> i32 {
        self.raw().opt.integrator
    }
    pub fn body_mass(&self) -> &[f64] {
        self.array(self.raw().body_mass, self.nbody())
    }
    /// Initial qpos of the model (`qpos0`).
    pub fn qpos0(&self) -> &[f64] {
        self.array(self.raw().qpos0, self.nq())
    }
    /// (lo, hi) pairs, one per actuator.
    pub fn actuator_ctrlrange(&self) -> &[f64] {
        self.array(self.raw().actuator_ctrlrange, 2 * self.nu())
    }

    /// The id of a named object, if the model has it.
    pub fn id(&self, kind: ObjKind, name: &str) -> Option<usize> {
        let c_name = CString::new(name).ok()?;
        // SAFETY: model valid, name NUL-terminated; mj_name2id only reads.
        let id = unsafe { sys::mj_name2id(self.ptr.as_ptr(), kind.raw(), c_name.as_ptr()) };
        usize::try_from(id).ok()
    }

    /// Like [`Model::id`], but a missing name is an error naming it.
    pub fn require_id(&self, kind: ObjKind, name: &str) -> Result<usize, Error> {
        self.id(kind, name).ok_or_else(|| Error::MissingName {
            kind: format!("{kind:?}").to_lowercase(),
            name: name.into(),
        })
    }

    /// The name of object `id`, or "" when it has none.
    pub fn name(&self, kind: ObjKind, id: usize) -> String {
        let Ok(id) = c_int::try_from(id) else {
            return String::new();
        };
        // SAFETY: model valid; mj_id2name returns null for an id out of range, or a pointer
        // into the model's names buffer.
        let p = unsafe { sys::mj_id2name(self.ptr.as_ptr(), kind.raw(), id) };
        if p.is_null() {
            return String::new();
        }
        // SAFETY: names in the buffer are NUL-terminated.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: ptr is a model from mj_loadXML; every Data holds an Arc to it, so none
        // outlives it.
        unsafe { sys::mj_deleteModel(self.ptr.as_ptr()) }
    }
}

/// One simulation state of a model.
pub struct Data {
    model: Arc<Model>,
    ptr: NonNull<sys::mjData>,
}

// SAFETY: the mjData is owned exclusively by this value and MuJoCo keeps no thread-local
// reference to it between calls, so it may move between threads.
unsafe impl Send for Data {}

macro_rules! data_array {
    ($(#[$doc:meta])* $get:ident, $get_mut:ident, $field:ident, |$m:ident| $len:expr) => {
        $(#[$doc])*
        pub fn $get(&self) -> &[f64] {
            let $m = &*self.model;
            let n = $len;
            // SAFETY: mj_makeData allocates this array with exactly `n` entries (sizes from
            // mjdata.h); it lives as long as self and is borrowed immutably with it.
            unsafe { slice_or_empty(self.raw().$field, n) }
        }
        $(#[$doc])*
        pub fn $get_mut(&mut self) -> &mut [f64] {
            let $m = &*self.model;
            let n = $len;
            // SAFETY: as above, borrowed mutably with self.
            unsafe { slice_or_empty_mut(self.raw().$field, n) }
        }
    };
}

macro_rules! data_view {
    ($(#[$doc:meta])* $get:ident, $field:ident, |$m:ident| $len:expr) => {
        $(#[$doc])*
        pub fn $get(&self) -> &[f64] {
            let $m = &*self.model;
            let n = $len;
            // SAFETY: as in data_array.
            unsafe { slice_or_empty(self.raw().$field, n) }
        }
    };
}

/// # Safety
/// `ptr` must point to `n` initialised f64 that outlive the returned borrow.
unsafe fn slice_or_empty<'a>(ptr: *const f64, n: usize) -> &'a [f64] {
    if n == 0 {
        &[]
    } else {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts(ptr, n) }
    }
}

/// # Safety
/// As [`slice_or_empty`], and nothing else may access the array during the borrow.
unsafe fn slice_or_empty_mut<'a>(ptr: *mut f64, n: usize) -> &'a mut [f64] {
    if n == 0 {
        &mut []
    } else {
        // SAFETY: guaranteed by the caller.
        unsafe { std::slice::from_raw_parts_mut(ptr, n) }
    }
}

impl Data {
    pub fn new(model: &Arc<Model>) -> Result<Data, Error> {
        // SAFETY: the model is valid; mj_makeData returns null on allocation failure.
        let raw = unsafe { sys::mj_makeData(model.ptr.as_ptr()) };
        let ptr = NonNull::new(raw).ok_or(Error::DataAlloc)?;
        Ok(Data {
            model: Arc::clone(model),
            ptr,
        })
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The raw data, for MuJoCo's renderer (`mjv_updateScene` reads the state through it).
    pub fn as_raw(&mut self) -> *mut sys::mjData {
        self.ptr.as_ptr()
    }

    fn raw(&self) -> &sys::mjData {
        // SAFETY: ptr came from mj_makeData and lives until drop.
        unsafe { self.ptr.as_ref() }
    }

    fn raw_mut(&mut self) -> &mut sys::mjData {
        // SAFETY: as above, and &mut self gives exclusive access.
        unsafe { self.ptr.as_mut() }
    }

    /// One `mj_step`.
    pub fn step(&mut self) {
        // SAFETY: model and data belong together (data was made from this model).
        unsafe { sys::mj_step(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_forward`: recomputes everything derived from the state without integrating.
    pub fn forward(&mut self) {
        // SAFETY: as in step.
        unsafe { sys::mj_forward(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_rnePostConstraint`: fills cacc, cfrc_int and cfrc_ext.
    pub fn rne_post_constraint(&mut self) {
        // SAFETY: as in step.
        unsafe { sys::mj_rnePostConstraint(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    /// `mj_resetData`: the model's initial state, warm start and time zeroed.
    pub fn reset(&mut self) {
        // SAFETY: as in step.
        unsafe { sys::mj_resetData(self.model.ptr.as_ptr(), self.ptr.as_ptr()) }
    }

    pub fn time(&self) -> f64 {
        self.raw().time
    }

    pub fn set_time(&mut self, time: f64) {
        self.raw_mut().time = time;
    }

    data_array!(qpos, qpos_mut, qpos, |m| m.nq());
    data_array!(qvel, qvel_mut, qvel, |m| m.nv());
    data_array!(
        /// Controls; MuJoCo clamps them to ctrlrange internally but keeps the given values.
        ctrl, ctrl_mut, ctrl, |m| m.nu());
    data_array!(qacc_warmstart, qacc_warmstart_mut, qacc_warmstart, |m| m
        .nv());
    data_view!(
        /// Body frame positions, nbody x 3.
        xpos, xpos, |m| 3 * m.nbody());
    data_view!(
        /// Body centre-of-mass positions, nbody x 3.
        xipos, xipos, |m| 3 * m.nbody());
    data_view!(
        /// Site positions, nsite x 3.
        site_xpos, site_xpos, |m| 3 * m.nsite());
    data_view!(
        /// Body inertias in the com frame, nbody x 10.
        cinert, cinert, |m| 10 * m.nbody());
    data_view!(
        /// Body velocities in the com frame, nbody x 6.
        cvel, cvel, |m| 6 * m.nbody());
    data_view!(qfrc_actuator, qfrc_actuator, |m| m.nv());
    data_view!(qfrc_constraint, qfrc_constraint, |m| m.nv());
    data_view!(
        /// External contact forces, nbody x 6; filled by rnePostConstraint only.
        cfrc_ext, cfrc_ext, |m| 6 * m.nbody());

    /// The first warning MuJoCo raised since the last call, if any, and clears the counters
    /// (so MuJoCo reports the next occurrence again instead of only the first per run).
    pub fn take_warning(&mut self) -> Option<SimWarning> {
        let warnings = &mut self.raw_mut().warning;
        let kind = warnings.iter().position(|w| w.number > 0)?;
        let info = warnings[kind].lastinfo;
        for w in warnings.iter_mut() {
            *w = sys::mjWarningStat::default();
        }
        let message = LAST_WARNING.with(|w| std::mem::take(&mut *w.borrow_mut()));
        Some(SimWarning {
            kind: WARNING_KINDS[kind],
            info,
            message,
        })
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: ptr came from mj_makeData and is dropped once.
        unsafe { sys::mj_deleteData(self.ptr.as_ptr()) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PENDULUM: &str = r#"<mujoco model="p">
      <option timestep="0.01"/>
      <worldbody><body name="pole"><joint name="hinge" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 1" size="0.05" mass="1"/>
        <site name="tip" pos="0 0 1"/></body></worldbody>
      <actuator><motor joint="hinge" ctrlrange="-1 1" ctrllimited="true"/></actuator>
    </mujoco>"#;

    #[test]
    fn loads_from_a_string_and_looks_names_up() {
        let m = Model::from_xml_str("pendulum.xml", PENDULUM).unwrap();
        assert_eq!(
            (m.nq(), m.nv(), m.nu(), m.nbody(), m.nsite()),
            (1, 1, 1, 2, 1)
        );
        assert_eq!(m.timestep(), 0.01);
        assert_eq!(m.id(ObjKind::Body, "pole"), Some(1));
        assert_eq!(m.id(ObjKind::Joint, "hinge"), Some(0));
        assert_eq!(m.id(ObjKind::Site, "nope"), None);
        assert_eq!(m.name(ObjKind::Body, 1), "pole");
        assert_eq!(m.actuator_ctrlrange(), [-1.0, 1.0]);
        assert!(
            m.require_id(ObjKind::Body, "nope")
                .unwrap_err()
                .to_string()
                .contains("nope")
        );
    }

    #[test]
    fn a_broken_model_reports_mujocos_reason() {
        let err = Model::from_xml_str(
            "bad.xml",
            "<mujoco><worldbody><body><joint type=\"bogus\"/></body></worldbody></mujoco>",
        )
        .err()
        .unwrap()
        .to_string();
        assert!(err.contains("bad.xml"), "{err}");
        assert!(
            err.to_lowercase().contains("bogus") || err.contains("type"),
            "{err}"
        );
        let missing = Model::from_xml_file(Path::new("/nonexistent/model.xml"))
            .err()
            .unwrap();
        assert!(
            missing.to_string().contains("/nonexistent/model.xml"),
            "{missing}"
        );
    }

    #[test]
    fn steps_and_reports_bad_numbers_as_warnings() {
        let m = Model::from_xml_str("pendulum.xml", PENDULUM).unwrap();
        let mut d = Data::new(&m).unwrap();
        d.qpos_mut()[0] = 0.3;
        d.forward();
        d.step();
        assert!(d.take_warning().is_none());
        assert!(d.qvel()[0] != 0.0);
        assert_eq!(d.time(), 0.01);
        d.qvel_mut()[0] = f64::NAN;
        d.step();
        let w = d
            .take_warning()
            .expect("MuJoCo should flag the NaN velocity");
        assert_eq!(w.kind, "bad qvel");
        assert!(
            w.message.contains("qvel") || w.message.contains("Nan"),
            "{w:?}"
        );
        // MuJoCo resets the data on a bad number, so the state is finite again.
        assert!(d.qvel()[0].is_finite());
        assert!(
            d.take_warning().is_none(),
            "counters are cleared after taking"
        );
    }
}
