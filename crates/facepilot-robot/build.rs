//! Compiles the board's own state machine (`firmware/facepilot_board/board_logic.c`, which the
//! sketch runs on the microcontroller) for the host: the emulator the bridge is tested against.

fn main() {
    let dir = std::path::Path::new("../../firmware/facepilot_board");
    println!("cargo:rerun-if-changed={}", dir.join("board_logic.c").display());
    println!("cargo:rerun-if-changed={}", dir.join("board_logic.h").display());
    cc::Build::new()
        .file(dir.join("board_logic.c"))
        .warnings(true)
        .extra_warnings(true)
        .compile("facepilot_board_logic");
}
