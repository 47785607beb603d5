//! Whether this CPU has the instruction-set extensions the build was compiled for. On x86-64
//! the workspace targets x86-64-v3 (`.cargo/config.toml`), and on an older CPU the first AVX2
//! instruction would kill the process with SIGILL and no word of why; the binaries and the
//! Python module ask here first. `is_x86_feature_detected!` cannot answer: it is folded to
//! `true` for every feature the build enables. So CPUID is read directly, in straight-line
//! integer code that any x86-64 can run.

use std::fmt;

/// The extensions the build enabled that this CPU lacks: a bit per entry of [`FEATURES`], so
/// that nothing here is wide enough for the compiler to move with vector instructions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Unsupported {
    bits: u16,
}

/// (name, whether the build enabled it).
macro_rules! built {
    ($name:literal) => {
        (
            $name,
            cfg!(all(target_arch = "x86_64", target_feature = $name)),
        )
    };
}

/// The extensions checked (x86-64-v3's beyond the baseline, and AVX-512's foundation for a
/// build with `-C target-cpu=native` on a CPU that has it), in the order of the bits, each
/// with whether the build enabled it.
const FEATURES: [(&str, bool); 11] = [
    built!("avx"),
    built!("avx2"),
    built!("fma"),
    built!("bmi1"),
    built!("bmi2"),
    built!("f16c"),
    built!("lzcnt"),
    built!("movbe"),
    built!("popcnt"),
    built!("sse4.2"),
    built!("avx512f"),
];

impl Unsupported {
    pub fn missing(&self) -> impl Iterator<Item = &'static str> + '_ {
        FEATURES
            .iter()
            .enumerate()
            .filter(|&(k, _)| self.bits >> k & 1 == 1)
            .map(|(_, &(name, _))| name)
    }
}

impl fmt::Display for Unsupported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("this build uses instructions that this CPU does not have (")?;
        for (k, name) in self.missing().enumerate() {
            if k > 0 {
                f.write_str(", ")?;
            }
            f.write_str(name)?;
        }
        f.write_str(
            "); the default build targets x86-64-v3 (.cargo/config.toml). Rebuild for this CPU \
             with RUSTFLAGS=\"-C target-cpu=native\" (or \"-C target-cpu=x86-64\")",
        )
    }
}

/// The bits of [`FEATURES`] that the build enabled.
const BUILT: u16 = {
    let mut bits = 0;
    let mut k = 0;
    while k < FEATURES.len() {
        bits |= (FEATURES[k].1 as u16) << k;
        k += 1;
    }
    bits
};

/// Ok when the CPU has every extension the build was compiled with (always, off x86-64).
#[inline(never)]
pub fn check() -> Result<(), Unsupported> {
    unsupported(BUILT, cpu_flags())
}

/// The CPUID words the checks read: leaf 1 ECX, leaf 7 EBX, leaf 0x8000_0001 ECX.
#[derive(Clone, Copy, Debug, Default)]
struct Flags {
    l1_ecx: u32,
    l7_ebx: u32,
    ext_ecx: u32,
}

#[cfg(target_arch = "x86_64")]
fn cpu_flags() -> Flags {
    use std::arch::x86_64::{__cpuid, __cpuid_count};
    let top = __cpuid(0).eax;
    let top_ext = __cpuid(0x8000_0000).eax;
    Flags {
        l1_ecx: if top >= 1 { __cpuid(1).ecx } else { 0 },
        l7_ebx: if top >= 7 { __cpuid_count(7, 0).ebx } else { 0 },
        ext_ecx: if top_ext >= 0x8000_0001 {
            __cpuid(0x8000_0001).ecx
        } else {
            0
        },
    }
}

#[cfg(not(target_arch = "x86_64"))]
fn cpu_flags() -> Flags {
    Flags::default()
}

/// The extensions of `built` that the flags do not show.
fn unsupported(built: u16, f: Flags) -> Result<(), Unsupported> {
    let bit = |word: u32, b: u32| (word >> b & 1) as u16;
    // AVX also needs the OS to save the YMM registers (OSXSAVE); every kernel that knows AVX
    // does, so XCR0 itself is not read.
    let has = (bit(f.l1_ecx, 28) & bit(f.l1_ecx, 27))
        | bit(f.l7_ebx, 5) << 1
        | bit(f.l1_ecx, 12) << 2
        | bit(f.l7_ebx, 3) << 3
        | bit(f.l7_ebx, 8) << 4
        | bit(f.l1_ecx, 29) << 5
        | bit(f.ext_ecx, 5) << 6
        | bit(f.l1_ecx, 22) << 7
        | bit(f.l1_ecx, 23) << 8
        | bit(f.l1_ecx, 20) << 9
        | bit(f.l7_ebx, 16) << 10;
    match built & !has {
        0 => Ok(()),
        bits => Err(Unsupported { bits }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every extension checked, with OSXSAVE (Haswell's flags and AVX-512F).
    const ALL_FLAGS: Flags = Flags {
        l1_ecx: (1 << 28) | (1 << 27) | (1 << 12) | (1 << 29) | (1 << 22) | (1 << 23) | (1 << 20),
        l7_ebx: (1 << 5) | (1 << 3) | (1 << 8) | (1 << 16),
        ext_ecx: 1 << 5,
    };

    #[test]
    fn the_cpu_that_runs_the_tests_runs_the_build() {
        // The tests are built for the same target: had this CPU lacked one of its extensions
        // they would not have got this far, so the check must agree.
        assert_eq!(check(), Ok(()));
    }

    #[test]
    fn each_extension_is_read_from_its_own_cpuid_bit() {
        let all = (1u16 << FEATURES.len()) - 1;
        assert_eq!(unsupported(all, ALL_FLAGS), Ok(()));
        // Clearing one CPUID bit at a time takes away exactly the extension it stands for.
        let bits = [
            (0, 28, "avx"),
            (1, 5, "avx2"),
            (0, 12, "fma"),
            (1, 3, "bmi1"),
            (1, 8, "bmi2"),
            (0, 29, "f16c"),
            (2, 5, "lzcnt"),
            (0, 22, "movbe"),
            (0, 23, "popcnt"),
            (0, 20, "sse4.2"),
            (1, 16, "avx512f"),
        ];
        for (word, b, name) in bits {
            let mut f = ALL_FLAGS;
            let w = [&mut f.l1_ecx, &mut f.l7_ebx, &mut f.ext_ecx];
            *w.into_iter().nth(word).unwrap() &= !(1 << b);
            let e = unsupported(all, f).expect_err(name);
            assert_eq!(e.missing().collect::<Vec<_>>(), vec![name]);
            // A build without that extension does not need it.
            let k = FEATURES.iter().position(|&(n, _)| n == name).unwrap();
            assert_eq!(unsupported(all & !(1 << k), f), Ok(()));
        }
    }

    #[test]
    fn the_build_bits_are_the_build_target_features() {
        let on = [
            cfg!(all(target_arch = "x86_64", target_feature = "avx")),
            cfg!(all(target_arch = "x86_64", target_feature = "avx2")),
            cfg!(all(target_arch = "x86_64", target_feature = "fma")),
            cfg!(all(target_arch = "x86_64", target_feature = "bmi1")),
            cfg!(all(target_arch = "x86_64", target_feature = "bmi2")),
            cfg!(all(target_arch = "x86_64", target_feature = "f16c")),
            cfg!(all(target_arch = "x86_64", target_feature = "lzcnt")),
            cfg!(all(target_arch = "x86_64", target_feature = "movbe")),
            cfg!(all(target_arch = "x86_64", target_feature = "popcnt")),
            cfg!(all(target_arch = "x86_64", target_feature = "sse4.2")),
            cfg!(all(target_arch = "x86_64", target_feature = "avx512f")),
        ];
        for (k, &on) in on.iter().enumerate() {
            assert_eq!(BUILT >> k & 1 == 1, on, "{}", FEATURES[k].0);
        }
    }

    #[test]
    fn avx_without_os_support_counts_as_missing() {
        let f = Flags {
            l1_ecx: ALL_FLAGS.l1_ecx & !(1 << 27),
            ..ALL_FLAGS
        };
        let e = unsupported(0b1, f).expect_err("OSXSAVE clear");
        assert_eq!(e.missing().collect::<Vec<_>>(), vec!["avx"]);
    }

    #[test]
    fn the_message_names_what_is_missing_and_how_to_rebuild() {
        let e = unsupported(BUILT | 0b111, Flags::default()).expect_err("no extensions at all");
        let text = e.to_string();
        assert!(text.contains("(avx, avx2, fma"), "{text}");
        assert!(text.contains("target-cpu=native"), "{text}");
    }
}
