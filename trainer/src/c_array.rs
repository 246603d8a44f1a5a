//! A model file as C source: an aligned `const uint8_t` array for flash, and its header.
//!
//! This is what TFLite-Micro users generate with `xxd -i`, plus what they usually have to
//! look up by hand: the format, the scene and the CRC in a comment, the length as a constant,
//! and an alignment attribute. The bytes are the `.wdrq` file unchanged, so `wdrq_model_init`
//! (policy-ffi) validates them on the chip exactly as it would a file.

use std::fmt::Write as _;

use policy_core::model::ModelView;

/// Why C source cannot be written.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum CArrayError {
    /// The symbol is not a C identifier.
    Symbol(String),
    /// The symbol is an identifier the generated files cannot declare: a C or C++ keyword,
    /// a name reserved to the implementation, or one their headers define.
    ReservedSymbol {
        /// The symbol.
        symbol: String,
        /// Why it is taken.
        why: &'static str,
    },
    /// The bytes are not a valid model file.
    Model(policy_core::model::ModelError),
}

impl std::fmt::Display for CArrayError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Symbol(s) => write!(
                f,
                "C symbol {s:?} is not an identifier (letters, digits and '_', not starting \
                 with a digit, at most 63 characters)"
            ),
            Self::ReservedSymbol { symbol, why } => write!(
                f,
                "C symbol {symbol:?} cannot be declared: {why}; choose another name"
            ),
            Self::Model(e) => write!(f, "model file: {e}"),
        }
    }
}

impl std::error::Error for CArrayError {}

/// The two files: `header` (declarations) and `source` (the array).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CArray {
    /// The `.h` file.
    pub header: String,
    /// The `.c` file.
    pub source: String,
}

/// Whether `s` is a C identifier that is not reserved (no leading `__` or `_` + capital).
fn is_identifier(s: &str) -> bool {
    let b = s.as_bytes();
    !b.is_empty()
        && b.len() <= 63
        && !b[0].is_ascii_digit()
        && b.iter().all(|c| c.is_ascii_alphanumeric() || *c == b'_')
        && !(b[0] == b'_' && b.len() > 1 && (b[1] == b'_' || b[1].is_ascii_uppercase()))
}

/// Keywords of C (to C23) and C++ (to C++23), in either of which the header is compiled.
const KEYWORDS: [&str; 106] = [
    "_Alignas",
    "_Alignof",
    "_Atomic",
    "_BitInt",
    "_Bool",
    "_Complex",
    "_Decimal128",
    "_Decimal32",
    "_Decimal64",
    "_Generic",
    "_Imaginary",
    "_Noreturn",
    "_Static_assert",
    "_Thread_local",
    "alignas",
    "alignof",
    "and",
    "and_eq",
    "asm",
    "auto",
    "bitand",
    "bitor",
    "bool",
    "break",
    "case",
    "catch",
    "char",
    "char16_t",
    "char32_t",
    "char8_t",
    "class",
    "co_await",
    "co_return",
    "co_yield",
    "compl",
    "concept",
    "const",
    "const_cast",
    "consteval",
    "constexpr",
    "constinit",
    "continue",
    "decltype",
    "default",
    "delete",
    "do",
    "double",
    "dynamic_cast",
    "else",
    "enum",
    "explicit",
    "export",
    "extern",
    "false",
    "float",
    "for",
    "friend",
    "goto",
    "if",
    "inline",
    "int",
    "long",
    "mutable",
    "namespace",
    "new",
    "noexcept",
    "not",
    "not_eq",
    "nullptr",
    "operator",
    "or",
    "or_eq",
    "private",
    "protected",
    "public",
    "register",
    "reinterpret_cast",
    "requires",
    "restrict",
    "return",
    "short",
    "signed",
    "sizeof",
    "static",
    "static_assert",
    "static_cast",
    "struct",
    "switch",
    "template",
    "this",
    "thread_local",
    "throw",
    "true",
    "try",
    "typedef",
    "typeid",
    "typename",
    "typeof",
    "typeof_unqual",
    "union",
    "unsigned",
    "using",
    "virtual",
    "void",
    "volatile",
    "wchar_t",
];

/// Macros the generated files and the headers they include (`stddef.h`, `stdint.h`) define.
const DEFINED: [&str; 3] = ["NULL", "offsetof", "WDRQ_MODEL_ALIGNED"];

/// Why the identifier `s` cannot name the array, if it cannot (see [`CArrayError`]).
fn reserved(s: &str) -> Option<&'static str> {
    if KEYWORDS.contains(&s) {
        Some("it is a C or C++ keyword")
    } else if s.starts_with('_') {
        // `_x` is reserved at file scope, and the include guard `_X_H` made from it always.
        Some("names starting with '_' are reserved to the C implementation")
    } else if s.contains("__") {
        Some("names containing \"__\" are reserved to the C++ implementation")
    } else if s.ends_with("_t") {
        Some("names ending in \"_t\" are reserved for types (stdint.h, POSIX)")
    } else if DEFINED.contains(&s) {
        Some("the generated files or the headers they include define it")
    } else {
        None
    }
}

/// Checks that `symbol` can name the array in C and C++ (what [`c_array`] checks first), so
/// a command can refuse it before any work.
pub fn check_symbol(symbol: &str) -> Result<(), CArrayError> {
    if !is_identifier(symbol) {
        return Err(CArrayError::Symbol(symbol.to_string()));
    }
    match reserved(symbol) {
        Some(why) => Err(CArrayError::ReservedSymbol {
            symbol: symbol.to_string(),
            why,
        }),
        None => Ok(()),
    }
}

/// A one-paragraph description of the model: format, id, size, network and scene.
fn describe(view: &ModelView<'_>, len: usize) -> String {
    let h = view.header();
    let s = &h.scene;
    format!(
        "format {}, model id (payload CRC-32) 0x{:08x}, {} bytes\n\
         network {}-{}-{}-{}, trained by {:?} with seed {}\n\
         scene: map [{}, {}] x [{}, {}], goal at ({}, {}) radius {}, {} obstacles",
        h.quant.name(),
        view.model_id(),
        len,
        h.arch.inputs,
        h.arch.hidden1,
        h.arch.hidden2,
        h.arch.outputs,
        h.training.algorithm,
        h.training.seed,
        s.bounds.lo.x,
        s.bounds.hi.x,
        s.bounds.lo.y,
        s.bounds.hi.y,
        s.goal.center.x,
        s.goal.center.y,
        s.goal.radius,
        s.obstacles.len()
    )
}

/// The C files for `bytes` (a valid model file), declaring `symbol` and `symbol_len`;
/// `header_name` is what the source `#include`s.
pub fn c_array(bytes: &[u8], symbol: &str, header_name: &str) -> Result<CArray, CArrayError> {
    check_symbol(symbol)?;
    let view = ModelView::from_bytes(bytes).map_err(CArrayError::Model)?;
    let about: String = describe(&view, bytes.len())
        .lines()
        .map(|l| format!(" * {l}\n"))
        .collect();
    let guard = format!("{}_H", symbol.to_ascii_uppercase());
    let n = bytes.len();
    let header = format!(
        "/* Generated by `wdrq export --format c`: a wdrq model file for flash.\n\
         {about} * Validate it once with wdrq_model_init(&model, {symbol}, {symbol}_len, ...) \
         (include/wdrq.h). */\n\
         #ifndef {guard}\n#define {guard}\n\n\
         #include <stddef.h>\n#include <stdint.h>\n\n\
         #ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n\
         /* Bytes of the model file. */\n#define {guard_len} {n}u\n\n\
         /* The model file, 8-byte aligned, in read-only memory. */\n\
         extern const uint8_t {symbol}[{guard_len}];\n\
         /* Its length in bytes. */\nextern const size_t {symbol}_len;\n\n\
         #ifdef __cplusplus\n}}\n#endif\n\n#endif /* {guard} */\n",
        guard_len = format_args!("{}_LEN", symbol.to_ascii_uppercase()),
    );
    let mut source = format!(
        "/* Generated by `wdrq export --format c`: a wdrq model file for flash.\n{about} */\n\
         #include \"{header_name}\"\n\n\
         #if defined(__GNUC__) || defined(__clang__)\n\
         #define WDRQ_MODEL_ALIGNED __attribute__((aligned(8)))\n\
         #elif defined(_MSC_VER)\n#define WDRQ_MODEL_ALIGNED __declspec(align(8))\n\
         #else\n#define WDRQ_MODEL_ALIGNED\n#endif\n\n\
         WDRQ_MODEL_ALIGNED const uint8_t {symbol}[{}_LEN] = {{\n",
        symbol.to_ascii_uppercase()
    );
    for row in bytes.chunks(16) {
        source.push_str("   ");
        for b in row {
            // Writing to a String cannot fail.
            let _ = write!(source, " 0x{b:02x},");
        }
        source.push('\n');
    }
    let _ = write!(
        source,
        "}};\n\nconst size_t {symbol}_len = sizeof {symbol};\n"
    );
    Ok(CArray { header, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    const I8: &[u8] = include_bytes!("../../fixtures/dqn-i8.wdrq");

    #[test]
    fn symbols_must_be_identifiers() {
        for bad in ["", "1model", "a-b", "__x", "_X", "ä", &"a".repeat(64)] {
            assert!(
                matches!(c_array(I8, bad, "m.h"), Err(CArrayError::Symbol(_))),
                "{bad:?}"
            );
        }
        assert!(c_array(I8, "model_2", "m.h").is_ok());
    }

    #[test]
    fn keywords_and_reserved_names_are_refused() {
        for taken in [
            "int",
            "static",
            "class",
            "bool",
            "typename",
            "wchar_t",
            "void",
            "_model",
            "a__b",
            "size_t",
            "NULL",
            "WDRQ_MODEL_ALIGNED",
        ] {
            let err = c_array(I8, taken, "m.h").unwrap_err();
            assert!(
                matches!(err, CArrayError::ReservedSymbol { .. }),
                "{taken:?}: {err}"
            );
            assert!(err.to_string().contains(taken), "{err}");
        }
        let err = c_array(I8, "int", "m.h").unwrap_err().to_string();
        assert!(err.contains("keyword"), "{err}");
    }

    #[test]
    fn the_array_holds_the_file_and_the_comment_names_it() {
        let c = c_array(I8, "policy_i8", "policy_i8.h").unwrap();
        let view = ModelView::from_bytes(I8).unwrap();
        assert!(c.header.contains(&format!("0x{:08x}", view.model_id())));
        assert!(c.header.contains("format i8,"));
        assert!(c
            .header
            .contains(&format!("#define POLICY_I8_LEN {}u", I8.len())));
        assert!(c.source.contains("#include \"policy_i8.h\""));
        let bytes: Vec<u8> = c
            .source
            .split(['{', '}'])
            .nth(1)
            .unwrap()
            .split(',')
            .filter_map(|t| u8::from_str_radix(t.trim().trim_start_matches("0x"), 16).ok())
            .collect();
        assert_eq!(bytes, I8);
    }

    #[test]
    fn damaged_files_are_refused() {
        let mut bad = I8.to_vec();
        bad[200] ^= 1;
        assert!(matches!(
            c_array(&bad, "m", "m.h"),
            Err(CArrayError::Model(_))
        ));
    }
}
