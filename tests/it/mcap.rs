//! `run.mcap` read back with an independent reader (Foxglove's `mcap` Python package):
//! what `shoal sim` writes has a message for every trace row and every event, with the
//! same positions, and is the same file run after run. (`shoal up`'s is checked the
//! same way in tests/runtime.rs, and byte for byte against `shoal sim`'s under
//! `--lockstep` in tests/lockstep.rs.)

use std::fs;

use crate::common::*;

#[test]
fn shoal_sims_mcap_holds_every_sample_and_event_and_is_deterministic() {
    let _g = shared();
    let s = Scratch::new("mcap-sim");
    for (name, mission, origin) in [
        ("geo", "configs/geo/lake-latlon.toml", true),
        ("chain5", "configs/chain-5.toml", false),
    ] {
        let out = s.path(name);
        let st = std::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["sim", mission, "-q", "--set", "duration_s=300", "--out"])
            .arg(&out)
            .current_dir(root())
            .status()
            .unwrap();
        assert!(st.success(), "{mission}");
        assert_mcap_matches_run(&out, origin, true);
        let again = s.path(&format!("{name}-again"));
        let st = std::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["sim", mission, "-q", "--set", "duration_s=300", "--out"])
            .arg(&again)
            .current_dir(root())
            .status()
            .unwrap();
        assert!(st.success());
        assert!(
            fs::read(out.join("run.mcap")).unwrap() == fs::read(again.join("run.mcap")).unwrap(),
            "{mission}: run.mcap differs between two runs"
        );
    }
}
