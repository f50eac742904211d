//! An OpenGL context with no display: Mesa's OSMesa, loaded when the first frame is asked for.
//!
//! The library is opened at run time rather than linked, so `pofd` runs (and trains) on a
//! machine without it; only rendering needs it. It is opened `RTLD_GLOBAL` because MuJoCo's
//! own GL loader (in `mjr_makeContext`) looks `OSMesaGetProcAddress` up among the symbols the
//! process has already loaded.

use std::ffi::{CStr, c_int, c_uint, c_void};

use crate::error::{Error, Result};

const LIBRARY: &str = "libOSMesa.so.8";
const OSMESA_RGBA: c_uint = 0x1908;
const GL_UNSIGNED_BYTE: c_uint = 0x1401;

type CreateContextExt =
    unsafe extern "C" fn(c_uint, c_int, c_int, c_int, *mut c_void) -> *mut c_void;
type MakeCurrent = unsafe extern "C" fn(*mut c_void, *mut c_void, c_uint, c_int, c_int) -> u8;
type DestroyContext = unsafe extern "C" fn(*mut c_void);

/// A current OSMesa context on this thread (raw pointers keep it `!Send`, as GL contexts are).
pub struct OffscreenGl {
    context: *mut c_void,
    destroy: DestroyContext,
    /// The default framebuffer OSMesa draws into; MuJoCo renders to its own offscreen
    /// framebuffer object, but a context needs one bound.
    _buffer: Vec<u8>,
}

fn dl_error() -> String {
    // SAFETY: dlerror returns null or a NUL-terminated message owned by libc.
    let message = unsafe { libc::dlerror() };
    if message.is_null() {
        "unknown error".into()
    } else {
        // SAFETY: non-null, NUL-terminated, valid until the next dl* call on this thread.
        unsafe { CStr::from_ptr(message) }
            .to_string_lossy()
            .into_owned()
    }
}

/// `name` from the library, as a function pointer of type `F`.
///
/// # Safety
/// `F` must be the function's true C signature.
unsafe fn symbol<F: Copy>(library: *mut c_void, name: &CStr) -> Result<F> {
    // SAFETY: library is a handle from dlopen; name is NUL-terminated.
    let address = unsafe { libc::dlsym(library, name.as_ptr()) };
    if address.is_null() {
        return Err(Error::NoOffscreenGl {
            library: LIBRARY,
            reason: format!("no symbol {}", name.to_string_lossy()),
        });
    }
    // SAFETY: a function pointer has a data pointer's size on the platforms MuJoCo runs on,
    // and the caller vouches for the signature.
    Ok(unsafe { std::mem::transmute_copy::<*mut c_void, F>(&address) })
}

impl OffscreenGl {
    /// Opens OSMesa and makes an RGBA context with depth and stencil buffers current.
    pub fn new(width: u32, height: u32) -> Result<OffscreenGl> {
        let name = c"libOSMesa.so.8";
        // SAFETY: dlopen with a NUL-terminated name; the handle is never closed, since
        // MuJoCo keeps the GL function pointers it resolved through it.
        let library = unsafe { libc::dlopen(name.as_ptr(), libc::RTLD_NOW | libc::RTLD_GLOBAL) };
        if library.is_null() {
            return Err(Error::NoOffscreenGl {
                library: LIBRARY,
                reason: dl_error(),
            });
        }
        // SAFETY: the signatures are those of GL/osmesa.h.
        let (create, make_current, destroy) = unsafe {
            (
                symbol::<CreateContextExt>(library, c"OSMesaCreateContextExt")?,
                symbol::<MakeCurrent>(library, c"OSMesaMakeCurrent")?,
                symbol::<DestroyContext>(library, c"OSMesaDestroyContext")?,
            )
        };
        // SAFETY: RGBA, 24 depth bits, 8 stencil bits, no accumulation buffer, no sharing.
        let context = unsafe { create(OSMESA_RGBA, 24, 8, 0, std::ptr::null_mut()) };
        if context.is_null() {
            return Err(Error::Context("OSMesaCreateContextExt failed".into()));
        }
        let mut buffer = vec![0u8; width as usize * height as usize * 4];
        // SAFETY: the buffer holds width * height RGBA bytes and lives as long as the context.
        let ok = unsafe {
            make_current(
                context,
                buffer.as_mut_ptr().cast(),
                GL_UNSIGNED_BYTE,
                width as c_int,
                height as c_int,
            )
        };
        if ok == 0 {
            // SAFETY: the context was created above and is not current.
            unsafe { destroy(context) };
            return Err(Error::Context("OSMesaMakeCurrent failed".into()));
        }
        Ok(OffscreenGl {
            context,
            destroy,
            _buffer: buffer,
        })
    }
}

impl Drop for OffscreenGl {
    fn drop(&mut self) {
        // SAFETY: the context came from OSMesaCreateContextExt and is destroyed once.
        unsafe { (self.destroy)(self.context) }
    }
}
