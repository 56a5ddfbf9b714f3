//! Test support: a `#[repr(C)]` struct that mirrors a WGSL struct (a kernel's
//! parameters, an element of a storage array) must have the WGSL's size and
//! member offsets, or the kernel reads the wrong words on the GPU while the
//! host twin, which reads the Rust struct, still agrees with itself.
//! `assert_mirrors_wgsl!` checks both against the layout naga computes from
//! the kernel's WGSL; every mirrored struct has one such test
//! (`tests/wgsl_mirrors.rs` checks that none is missing).

use wgpu::naga;

/// Byte size and (name, offset) of each member of struct `name`, as naga
/// lays it out, in the WGSL of `sources` joined in order (a kernel's
/// preludes, then its file).
pub fn wgsl_struct_layout(sources: &[&str], name: &str) -> (usize, Vec<(String, usize)>) {
    let src = sources.join("\n");
    let module = naga::front::wgsl::parse_str(&src)
        .unwrap_or_else(|e| panic!("the WGSL does not parse:\n{}", e.emit_to_string(&src)));
    for (_, ty) in module.types.iter() {
        if let (Some(n), naga::TypeInner::Struct { members, span }) = (&ty.name, &ty.inner) {
            if n == name {
                let members = members
                    .iter()
                    .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize))
                    .collect();
                return (*span as usize, members);
            }
        }
    }
    panic!("the WGSL has no struct {name}");
}

/// Panics unless WGSL struct `wgsl` in `sources` is `size` bytes and its
/// members, padding (names starting with `_`) left out, are `fields`
/// (name, offset) in order.
pub fn assert_mirrors(
    rust: &str,
    size: usize,
    fields: &[(&str, usize)],
    sources: &[&str],
    wgsl: &str,
) {
    let (wgsl_size, members) = wgsl_struct_layout(sources, wgsl);
    let members: Vec<(&str, usize)> = members
        .iter()
        .filter(|(n, _)| !n.starts_with('_'))
        .map(|(n, o)| (n.as_str(), *o))
        .collect();
    assert_eq!(
        size, wgsl_size,
        "{rust} is {size} bytes, WGSL {wgsl} {wgsl_size}"
    );
    assert_eq!(
        fields,
        &members[..],
        "{rust}'s fields (name, byte offset) against WGSL {wgsl}'s members"
    );
}

/// `assert_mirrors_wgsl!(RustStruct, "WgslStruct", &[sources], [field, …])`:
/// the struct's size and the offsets of the listed fields (every field that
/// is not padding, named as in the WGSL) against the WGSL struct's. A Rust
/// array that the WGSL spells as several members is listed as
/// `field => ["member0", "member1", …]` (equal parts of it, in order). The
/// struct must be `bytemuck::Zeroable` (for the parts' sizes).
macro_rules! assert_mirrors_wgsl {
    ($t:ty, $wgsl:expr, $sources:expr, [$($field:ident $(=> [$($part:literal),+ $(,)?])?),* $(,)?]) => {{
        let mut fields: Vec<(&str, usize)> = Vec::new();
        $(
            let offset = std::mem::offset_of!($t, $field);
            let parts: &[&str] = &[$($($part),+)?];
            if parts.is_empty() {
                fields.push((stringify!($field), offset));
            } else {
                let zero = <$t as bytemuck::Zeroable>::zeroed();
                let part = std::mem::size_of_val(&zero.$field) / parts.len();
                for (i, name) in parts.iter().enumerate() {
                    fields.push((name, offset + i * part));
                }
            }
        )*
        $crate::gpu::layout::assert_mirrors(
            stringify!($t),
            std::mem::size_of::<$t>(),
            &fields,
            $sources,
            $wgsl,
        )
    }};
}
pub(crate) use assert_mirrors_wgsl;

#[cfg(test)]
#[allow(dead_code)] // the structs exist for their layouts
mod tests {
    use bytemuck::Zeroable;

    #[repr(C)]
    #[derive(Clone, Copy, Zeroable)]
    struct Good {
        a: u32,
        b: [f32; 4],
        _pad: [u32; 3],
    }

    const WGSL: &str =
        "struct Good { a: u32, _p0: u32, _p1: u32, _p2: u32, b: vec4<f32>, _p3: vec3<u32> }
        @group(0) @binding(0) var<uniform> g: Good;
        @compute @workgroup_size(1) fn main() { _ = g.a; }";

    #[test]
    fn a_struct_laid_out_as_the_wgsl_passes() {
        // Rust puts b at 4, the WGSL at 16 (vec4's alignment): not a mirror.
        let r = std::panic::catch_unwind(|| assert_mirrors_wgsl!(Good, "Good", &[WGSL], [a, b]));
        assert!(r.is_err(), "b's offset differs (4 against 16)");
        #[repr(C)]
        #[derive(Clone, Copy, Zeroable)]
        struct Aligned {
            a: u32,
            _p: [u32; 3],
            b: [f32; 4],
            _q: [u32; 4],
        }
        assert_mirrors_wgsl!(Aligned, "Good", &[WGSL], [a, b]);
        let missing =
            std::panic::catch_unwind(|| assert_mirrors_wgsl!(Aligned, "Good", &[WGSL], [a]));
        assert!(missing.is_err(), "a member not listed fails");
        let size = std::panic::catch_unwind(|| {
            #[repr(C)]
            #[derive(Clone, Copy, Zeroable)]
            struct Short {
                a: u32,
                _p: [u32; 3],
                b: [f32; 4],
            }
            assert_mirrors_wgsl!(Short, "Good", &[WGSL], [a, b])
        });
        assert!(size.is_err(), "32 bytes against the WGSL's 48");
    }

    #[test]
    fn an_array_can_stand_for_several_members() {
        const ROWS: &str =
            "struct Rows { n: u32, _p0: u32, _p1: u32, _p2: u32, r0: vec4<f32>, r1: vec4<f32> }
            @group(0) @binding(0) var<uniform> g: Rows;
            @compute @workgroup_size(1) fn main() { _ = g.n; }";
        #[repr(C)]
        #[derive(Clone, Copy, Zeroable)]
        struct Rows {
            n: u32,
            _p: [u32; 3],
            r: [[f32; 4]; 2],
        }
        assert_mirrors_wgsl!(Rows, "Rows", &[ROWS], [n, r => ["r0", "r1"]]);
        let swapped = std::panic::catch_unwind(
            || assert_mirrors_wgsl!(Rows, "Rows", &[ROWS], [n, r => ["r1", "r0"]]),
        );
        assert!(swapped.is_err(), "the parts are in order");
    }
}
