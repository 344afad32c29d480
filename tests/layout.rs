//! The module map of `docs/layout.md` is the one atop `src/lib.rs`: the same modules in
//! the same rows, every module of the map declared in `src/lib.rs` and its file present,
//! and every module `src/lib.rs` declares in the map.

use std::collections::BTreeMap;
use std::path::Path;

/// Row → module names, from the markdown table lines that start with `prefix` then
/// `| N | modules |`, module names in backticks (brackets around them ignored, a name
/// written twice, as in "`train` (feature `train`)", counted once).
fn rows(text: &str, prefix: &str) -> BTreeMap<u32, Vec<String>> {
    let mut map = BTreeMap::<u32, Vec<String>>::new();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix(prefix) else {
            continue;
        };
        let cells: Vec<&str> = rest.split('|').map(str::trim).collect();
        // ["", row, modules, concept, ...]
        let Some(row) = cells.get(1).and_then(|c| c.parse::<u32>().ok()) else {
            continue;
        };
        let names = cells[2].split('`').skip(1).step_by(2).map(str::to_string);
        map.entry(row).or_default().extend(names);
    }
    for names in map.values_mut() {
        names.sort();
        names.dedup();
    }
    map
}

fn read(path: &str) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    std::fs::read_to_string(root.join(path)).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn the_layout_documents_the_module_map_of_lib_rs() {
    let lib = read("src/lib.rs");
    let code = rows(&lib, "//! ");
    assert_eq!(code.len(), 9, "rows of src/lib.rs: {code:?}");
    assert!(code[&1].contains(&"geometry".to_string()), "{code:?}");
    let docs = rows(&read("docs/layout.md"), "");
    assert_eq!(docs, code, "docs/layout.md's rows against src/lib.rs's");

    let declared: Vec<&str> = lib
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod ")?.strip_suffix(';'))
        .collect();
    let mapped: Vec<&String> = code.values().flatten().collect();
    assert_eq!(declared.len(), mapped.len(), "{declared:?} vs {mapped:?}");
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    for m in mapped {
        assert!(declared.contains(&m.as_str()), "`{m}` is not declared");
        let file = root.join(format!("{m}.rs")).is_file() || root.join(m).join("mod.rs").is_file();
        assert!(file, "no src/{m}.rs nor src/{m}/mod.rs");
    }
}
