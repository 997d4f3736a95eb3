//! Uniform parameter blocks: each is declared once in Rust with [`uniform!`](crate::gpu::uniform)
//! and mirrored by a WGSL struct of the same fields, which a unit test per op compares with
//! naga's layouter ([`check_layout`]).

/// A `#[repr(C)]` block of 4-byte fields bound at binding 0 of a kernel. [`super::Plan`] pads
/// it to a multiple of 16 bytes, so no `_pad` fields are needed.
pub trait Uniform: bytemuck::Pod {
    const FIELDS: &'static [UniformField];
}

/// A field's name and byte offset.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UniformField {
    pub name: &'static str,
    pub offset: usize,
}

/// Declares a [`Uniform`] struct: `uniform! { struct Params { in_c: u32, scale: f32 } }`.
macro_rules! uniform {
    ($(#[$meta:meta])* $vis:vis struct $name:ident { $($field:ident: $ty:ty),* $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name {
            $($field: $ty),*
        }
        impl $crate::gpu::Uniform for $name {
            const FIELDS: &'static [$crate::gpu::UniformField] = &[$(
                $crate::gpu::UniformField {
                    name: stringify!($field),
                    offset: std::mem::offset_of!($name, $field),
                }
            ),*];
        }
    };
}
pub(crate) use uniform;

/// Checks that the uniform at binding 0 of `kernel`'s entry point has the fields of `P`, in
/// order, at the same offsets, and `P`'s size.
#[cfg(test)]
pub(crate) fn check_layout<P: Uniform>(kernel: super::Kernel) -> Result<(), String> {
    let name = kernel.describe();
    let module = kernel.parse()?;
    let entry = module
        .entry_points
        .iter()
        .find(|e| e.name == kernel.entry())
        .ok_or(format!("{name}: no entry point {}", kernel.entry()))?;
    let binding0 = Some(naga::ResourceBinding {
        group: 0,
        binding: 0,
    });
    let uniform = entry
        .function
        .expressions
        .iter()
        .filter_map(|(_, e)| match e {
            naga::Expression::GlobalVariable(g) => Some(&module.global_variables[*g]),
            _ => None,
        })
        .find(|g| g.space == naga::AddressSpace::Uniform && g.binding == binding0)
        .ok_or(format!(
            "{name}: {} reads no uniform at binding 0",
            kernel.entry()
        ))?;
    let mut layouter = naga::proc::Layouter::default();
    layouter
        .update(module.to_ctx())
        .map_err(|e| format!("{name}: {e}"))?;
    let naga::TypeInner::Struct { members, .. } = &module.types[uniform.ty].inner else {
        return Err(format!("{name}: the uniform is not a struct"));
    };
    let wgsl: Vec<(String, usize)> = members
        .iter()
        .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize))
        .collect();
    let rust: Vec<(String, usize)> = P::FIELDS
        .iter()
        .map(|f| (f.name.to_string(), f.offset))
        .collect();
    let wgsl_size = layouter[uniform.ty].size as usize;
    if wgsl != rust || wgsl_size != std::mem::size_of::<P>() {
        return Err(format!(
            "{name}: WGSL {wgsl:?} ({wgsl_size} bytes) != Rust {rust:?} ({} bytes)",
            std::mem::size_of::<P>()
        ));
    }
    Ok(())
}
