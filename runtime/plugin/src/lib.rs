//! The behaviour plugin ABI, and the safe Rust side of it.
//!
//! ```
//! use tonus_plugin::{Activity, Behaviour, Descriptor, Input, Output, Param, ParamValues, export_behaviour};
//!
//! /// A viscous damper: torque against the velocity.
//! pub struct Damper { b: f64 }
//!
//! impl Behaviour for Damper {
//!     const DESCRIPTOR: Descriptor = Descriptor {
//!         name: c"damper",
//!         version: c"1.0.0",
//!         description: c"A viscous damper on every joint",
//!         params: &[Param::new(c"damping_nms_per_rad", c"N·m·s/rad", 0.0, 10.0, 0.5, c"Damping")],
//!         choices: &[],
//!         activity: Activity::Passive,
//!     };
//!     fn create(p: &ParamValues) -> Result<Self, String> {
//!         Ok(Damper { b: p.get("damping_nms_per_rad")? })
//!     }
//!     fn step(&mut self, input: &Input, output: &mut Output) {
//!         for i in 0..input.joint_count() {
//!             output.torque[i] = -self.b * input.joint[i].velocity;
//!         }
//!     }
//!     fn reset(&mut self) {}
//! }
//!
//! export_behaviour!(Damper);
//! # fn main() {
//! let table = unsafe { &*tonus_plugin_entry() };
//! assert_eq!(table.abi_version, tonus_plugin::ABI_VERSION);
//! # }
//! ```

#![warn(missing_docs)]

use core::ffi::{CStr, c_char, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// Version of the table layout; the host refuses any other.
pub const ABI_VERSION: u32 = 1;
/// Joints a plugin can act on (the C header's `TONUS_MAX_JOINTS`: checked
/// when this crate compiles).
pub const MAX_JOINTS: usize = 8;

/// The value of `#define NAME <digits>` in `header`, at compile time (0 when
/// it is not there).
const fn header_define(header: &[u8], name: &[u8]) -> usize {
    let mut i = 0;
    while i + name.len() < header.len() {
        let mut j = 0;
        while j < name.len() && header[i + j] == name[j] {
            j += 1;
        }
        if j == name.len() {
            let mut k = i + j;
            while k < header.len() && header[k] == b' ' {
                k += 1;
            }
            let mut value = 0;
            while k < header.len() && header[k].is_ascii_digit() {
                value = value * 10 + (header[k] - b'0') as usize;
                k += 1;
            }
            return value;
        }
        i += 1;
    }
    0
}

const _: () = assert!(
    header_define(
        include_bytes!("../include/tonus_plugin.h"),
        b"#define TONUS_MAX_JOINTS "
    ) == MAX_JOINTS,
    "MAX_JOINTS differs from the C header's TONUS_MAX_JOINTS"
);
/// Name of the one exported symbol.
pub const ENTRY_SYMBOL: &[u8] = b"tonus_plugin_entry";

/// A `'static` NUL-terminated string as the C side sees it.
#[repr(transparent)]
#[derive(Clone, Copy)]
pub struct CStrPtr(*const c_char);

// SAFETY: points at immutable 'static data.
unsafe impl Sync for CStrPtr {}
// SAFETY: as above.
unsafe impl Send for CStrPtr {}

impl CStrPtr {
    /// From a literal such as `c"lead-pipe"`.
    pub const fn new(s: &'static CStr) -> Self {
        Self(s.as_ptr())
    }

    /// Reads the string (the host does this once per library, not in loops).
    ///
    /// # Safety
    /// The pointer must be null or a valid NUL-terminated string.
    pub unsafe fn to_string_lossy(self) -> String {
        if self.0.is_null() {
            return String::new();
        }
        // SAFETY: guaranteed by the caller.
        unsafe { CStr::from_ptr(self.0) }
            .to_string_lossy()
            .into_owned()
    }
}

/// Kinematics of one joint, as the behaviour sees it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct JointInput {
    /// rad (m).
    pub position: f64,
    /// rad/s (m/s).
    pub velocity: f64,
    /// rad/s² (m/s²).
    pub acceleration: f64,
    /// Estimated torque the person applies, N·m (N).
    pub user_torque: f64,
}

/// One step's input.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct Input {
    /// Time since the behaviour was created, s.
    pub time_s: f64,
    /// Step period, s.
    pub dt_s: f64,
    /// Joints in use.
    pub joints: u32,
    /// Zero.
    pub reserved: u32,
    /// Per joint.
    pub joint: [JointInput; MAX_JOINTS],
}

impl Input {
    /// Joints in use, at most [`MAX_JOINTS`].
    pub fn joint_count(&self) -> usize {
        (self.joints as usize).min(MAX_JOINTS)
    }
}

/// One step's output.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub struct Output {
    /// Torque the behaviour renders on the person, N·m (N).
    pub torque: [f64; MAX_JOINTS],
    /// Optional stiffness for the controller, N·m/rad (N/m).
    pub stiffness: [f64; MAX_JOINTS],
    /// Optional damping for the controller, N·m·s/rad (N·s/m).
    pub damping: [f64; MAX_JOINTS],
    /// Bit i: joint i's impedance is valid.
    pub impedance_mask: u32,
    /// Zero.
    pub reserved: u32,
}

/// A numeric parameter: name (with its unit as suffix), unit, range, default, help.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Param {
    /// For example `tau_avg_flexion_nm`.
    pub name: CStrPtr,
    /// For example `N·m`.
    pub unit: CStrPtr,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Value when the session says nothing.
    pub default_value: f64,
    /// One line of meaning.
    pub help: CStrPtr,
}

impl Param {
    /// A parameter description.
    pub const fn new(
        name: &'static CStr,
        unit: &'static CStr,
        min: f64,
        max: f64,
        default_value: f64,
        help: &'static CStr,
    ) -> Self {
        Self {
            name: CStrPtr::new(name),
            unit: CStrPtr::new(unit),
            min,
            max,
            default_value,
            help: CStrPtr::new(help),
        }
    }
}

/// A value a choice option gives a parameter.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Setting {
    /// Parameter name.
    pub param: CStrPtr,
    /// Its value under this option.
    pub value: f64,
}

impl Setting {
    /// `param = value`.
    pub const fn new(param: &'static CStr, value: f64) -> Self {
        Self {
            param: CStrPtr::new(param),
            value,
        }
    }
}

/// One option of a choice, such as MAS `1+`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct ChoiceOption {
    /// What a session writes.
    pub name: CStrPtr,
    /// The parameters it sets.
    pub settings: *const Setting,
    /// How many.
    pub count: usize,
}

// SAFETY: points at immutable 'static data.
unsafe impl Sync for ChoiceOption {}

impl ChoiceOption {
    /// An option and its settings.
    pub const fn new(name: &'static CStr, settings: &'static [Setting]) -> Self {
        Self {
            name: CStrPtr::new(name),
            settings: settings.as_ptr(),
            count: settings.len(),
        }
    }
}

/// A clinical choice (preset selector), such as `mas` or `muscle`.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct Choice {
    /// The session key.
    pub key: CStrPtr,
    /// One line of meaning.
    pub help: CStrPtr,
    /// Its options.
    pub options: *const ChoiceOption,
    /// How many.
    pub count: usize,
    /// Index of the option used when the session says nothing.
    pub default_option: usize,
}

// SAFETY: points at immutable 'static data.
unsafe impl Sync for Choice {}

impl Choice {
    /// A choice with its options; `default_option` indexes `options`.
    pub const fn new(
        key: &'static CStr,
        help: &'static CStr,
        options: &'static [ChoiceOption],
        default_option: usize,
    ) -> Self {
        Self {
            key: CStrPtr::new(key),
            help: CStrPtr::new(help),
            options: options.as_ptr(),
            count: options.len(),
            default_option,
        }
    }
}

/// `create`: values in parameter order; NULL and a message on failure.
pub type CreateFn = unsafe extern "C" fn(*const f64, usize, *mut c_char, usize) -> *mut c_void;
/// `step`: 0, or non-zero for a fault.
pub type StepFn = unsafe extern "C" fn(*mut c_void, *const Input, *mut Output) -> i32;
/// `reset` and `destroy`.
pub type InstanceFn = unsafe extern "C" fn(*mut c_void);

/// The table `tonus_plugin_entry` returns.
#[repr(C)]
pub struct VTable {
    /// [`ABI_VERSION`].
    pub abi_version: u32,
    /// `size_of::<VTable>()`.
    pub size: u32,
    /// Behaviour name.
    pub name: CStrPtr,
    /// Plugin version.
    pub version: CStrPtr,
    /// One line.
    pub description: CStrPtr,
    /// Parameters.
    pub params: *const Param,
    /// How many.
    pub param_count: usize,
    /// Choices.
    pub choices: *const Choice,
    /// How many.
    pub choice_count: usize,
    /// Creates an instance.
    pub create: CreateFn,
    /// Steps an instance.
    pub step: StepFn,
    /// Resets an instance.
    pub reset: InstanceFn,
    /// Destroys an instance.
    pub destroy: InstanceFn,
    /// [`Activity`] as its number. A table that ends before it (a plugin
    /// built before it was added: `size` is [`VTABLE_V1_SIZE`]) is passive.
    pub activity: u32,
    /// Zero.
    pub reserved: u32,
}

/// The size of the first version-1 table, which ends at `destroy`: the
/// host reads what lies past it only from a table that says it is larger.
pub const VTABLE_V1_SIZE: usize = core::mem::offset_of!(VTable, activity);

/// Whether a behaviour only takes energy from the person (a resistance:
/// rigidity, spasticity, a spring, transparency) or may give it (an
/// assistance, a torque signal). The passivity controller keeps a passive
/// behaviour passive; an active one it only observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Activity {
    /// Takes energy from the person, never gives more than it took.
    Passive = 0,
    /// May put energy into the person by design.
    Active = 1,
}

impl Activity {
    /// The word `tonus plugins` prints.
    pub fn word(self) -> &'static str {
        match self {
            Activity::Passive => "passive",
            Activity::Active => "active",
        }
    }
}

// SAFETY: points at immutable 'static data and functions.
unsafe impl Sync for VTable {}

/// What a Rust behaviour declares about itself.
pub struct Descriptor {
    /// Behaviour name, as sessions write it.
    pub name: &'static CStr,
    /// Version.
    pub version: &'static CStr,
    /// One line.
    pub description: &'static CStr,
    /// Parameters, in the order `create` receives them.
    pub params: &'static [Param],
    /// Clinical choices.
    pub choices: &'static [Choice],
    /// Passive or active.
    pub activity: Activity,
}

/// The parameter values `create` receives, by name.
pub struct ParamValues<'a> {
    params: &'static [Param],
    values: &'a [f64],
}

impl<'a> ParamValues<'a> {
    /// Values in the order of `params`.
    pub fn new(params: &'static [Param], values: &'a [f64]) -> Self {
        Self { params, values }
    }

    /// The value of parameter `name`.
    pub fn get(&self, name: &str) -> Result<f64, String> {
        self.params
            .iter()
            .position(|p| {
                // SAFETY: descriptors are built from 'static C string literals.
                unsafe { CStr::from_ptr(p.name.0) }.to_bytes() == name.as_bytes()
            })
            .and_then(|i| self.values.get(i).copied())
            .ok_or_else(|| format!("no parameter {name:?}"))
    }
}

/// A behaviour written in Rust. Implement it, then call [`export_behaviour!`].
pub trait Behaviour: Sized + Send + 'static {
    /// Name, version, parameters and choices.
    const DESCRIPTOR: Descriptor;

    /// A new instance from checked parameter values.
    fn create(params: &ParamValues) -> Result<Self, String>;

    /// One step: no allocation, no locks, no I/O.
    fn step(&mut self, input: &Input, output: &mut Output);

    /// Back to the state right after `create`.
    fn reset(&mut self);
}

fn write_error(error: *mut c_char, len: usize, message: &str) {
    if error.is_null() || len == 0 {
        return;
    }
    let bytes = message.as_bytes();
    let n = bytes.len().min(len - 1);
    // SAFETY: the host gives `len` writable bytes at `error`.
    unsafe {
        core::ptr::copy_nonoverlapping(bytes.as_ptr(), error as *mut u8, n);
        *error.add(n) = 0;
    }
}

/// A panic inside `step` unwinds in the behaviour host's loop thread. The
/// default hook, with `RUST_BACKTRACE=1` in the environment (as many a
/// developer's shell has), symbolizes a backtrace there: on this machine it
/// stalled the loop about 50 ms (the controller fell back to the safe
/// behaviour for as long) and left 38 MB of debug information mapped in the
/// host. So a loaded plugin's panics print one line, the place and the
/// message, whatever the environment. Installed once, from `create` (which
/// the host calls off the loop thread); the hook is the plugin's own (a
/// `cdylib` has its own copy of std), so the host's panics are untouched.
fn quiet_panics() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        std::panic::set_hook(Box::new(|info| {
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "behaviour plugin {info}");
        }));
    });
}

unsafe extern "C" fn create_shim<B: Behaviour>(
    values: *const f64,
    count: usize,
    error: *mut c_char,
    error_len: usize,
) -> *mut c_void {
    quiet_panics();
    let params = B::DESCRIPTOR.params;
    if count != params.len() || (count > 0 && values.is_null()) {
        write_error(error, error_len, "wrong number of parameter values");
        return core::ptr::null_mut();
    }
    let slice = if count == 0 {
        &[][..]
    } else {
        // SAFETY: the host passes `count` values.
        unsafe { core::slice::from_raw_parts(values, count) }
    };
    match catch_unwind(|| B::create(&ParamValues::new(params, slice))) {
        Ok(Ok(b)) => Box::into_raw(Box::new(b)) as *mut c_void,
        Ok(Err(message)) => {
            write_error(error, error_len, &message);
            core::ptr::null_mut()
        }
        Err(_) => {
            write_error(error, error_len, "create panicked");
            core::ptr::null_mut()
        }
    }
}

unsafe extern "C" fn step_shim<B: Behaviour>(
    instance: *mut c_void,
    input: *const Input,
    output: *mut Output,
) -> i32 {
    if instance.is_null() || input.is_null() || output.is_null() {
        return 2;
    }
    // SAFETY: `instance` came from create_shim::<B>; input/output are valid for the call.
    let (b, input, output) = unsafe { (&mut *(instance as *mut B), &*input, &mut *output) };
    match catch_unwind(AssertUnwindSafe(|| b.step(input, output))) {
        Ok(()) => 0,
        Err(_) => 1,
    }
}

unsafe extern "C" fn reset_shim<B: Behaviour>(instance: *mut c_void) {
    if instance.is_null() {
        return;
    }
    // SAFETY: `instance` came from create_shim::<B>.
    let b = unsafe { &mut *(instance as *mut B) };
    let _ = catch_unwind(AssertUnwindSafe(|| b.reset()));
}

unsafe extern "C" fn destroy_shim<B: Behaviour>(instance: *mut c_void) {
    if instance.is_null() {
        return;
    }
    // SAFETY: `instance` came from create_shim::<B> and is destroyed once.
    let b = unsafe { Box::from_raw(instance as *mut B) };
    let _ = catch_unwind(AssertUnwindSafe(|| drop(b)));
}

/// The table for behaviour `B` (what [`export_behaviour!`] returns).
pub const fn vtable<B: Behaviour>() -> VTable {
    let d = B::DESCRIPTOR;
    VTable {
        abi_version: ABI_VERSION,
        size: core::mem::size_of::<VTable>() as u32,
        name: CStrPtr::new(d.name),
        version: CStrPtr::new(d.version),
        description: CStrPtr::new(d.description),
        params: d.params.as_ptr(),
        param_count: d.params.len(),
        choices: d.choices.as_ptr(),
        choice_count: d.choices.len(),
        create: create_shim::<B>,
        step: step_shim::<B>,
        reset: reset_shim::<B>,
        destroy: destroy_shim::<B>,
        activity: d.activity as u32,
        reserved: 0,
    }
}

/// Exports `$behaviour` as this library's plugin: defines `tonus_plugin_entry`.
#[macro_export]
macro_rules! export_behaviour {
    ($behaviour:ty) => {
        /// The plugin's entry point (tonus plugin ABI).
        #[unsafe(no_mangle)]
        pub extern "C" fn tonus_plugin_entry() -> *const $crate::VTable {
            static VTABLE: $crate::VTable = $crate::vtable::<$behaviour>();
            &VTABLE
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layouts_match_the_header() {
        // Sizes the C header implies on LP64.
        assert_eq!(core::mem::size_of::<JointInput>(), 32);
        assert_eq!(
            core::mem::size_of::<Input>(),
            8 + 8 + 4 + 4 + 32 * MAX_JOINTS
        );
        assert_eq!(core::mem::size_of::<Output>(), 3 * 8 * MAX_JOINTS + 8);
        assert_eq!(core::mem::size_of::<Param>(), 6 * 8);
        assert_eq!(core::mem::size_of::<Choice>(), 5 * 8);
        assert_eq!(VTABLE_V1_SIZE, 8 + 3 * 8 + 4 * 8 + 4 * 8);
        assert_eq!(core::mem::size_of::<VTable>(), VTABLE_V1_SIZE + 4 + 4);
    }
}

pub mod info;
pub use info::{ChoiceInfo, OptionInfo, ParamError, ParamInfo, PluginInfo, Value, linear_name};

/// The declaration of Rust behaviour `B`, read as the host reads a library's.
pub fn info_of<B: Behaviour>() -> PluginInfo {
    let table = vtable::<B>();
    // SAFETY: a table built by `vtable` from 'static literals.
    unsafe { PluginInfo::from_vtable(&table) }
}

/// A Rust behaviour created the way the host creates a loaded one: defaults,
/// then the choices and overrides in `entries`, each checked. For tests and
/// benches of plugin crates.
pub fn instantiate<B: Behaviour>(entries: &[(&str, Value)]) -> Result<B, String> {
    let owned: Vec<(String, Value)> = entries
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    let info = info_of::<B>();
    info.validate()?;
    let values = info.resolve(&owned).map_err(|errors| {
        errors
            .iter()
            .map(|e| e.to_string())
            .collect::<Vec<_>>()
            .join("; ")
    })?;
    B::create(&ParamValues::new(B::DESCRIPTOR.params, &values))
}
