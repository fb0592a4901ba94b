//! Loading a mission's link setup: the fleet key file (from the mission's `[link]
//! key_file`, relative to the mission file, or `--key`) and the codec keyed for this
//! mission and run.

use std::path::{Path, PathBuf};

use shoal_core::Mission;
use shoal_gateway::{check_modem_key, Codec, FleetKey, LinkKey};

/// A mission file with its text, as read from disk.
pub struct LoadedMission {
    pub path: PathBuf,
    pub text: String,
    pub mission: Mission,
}

/// Reads and validates a mission file; every problem is reported with the file name.
pub fn load_mission(path: &Path) -> Result<LoadedMission, String> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: cannot read: {e}"))?;
    let mission = Mission::parse(&text).map_err(|e| e.with_file(&name))?;
    Ok(LoadedMission {
        path: path.to_path_buf(),
        text,
        mission,
    })
}

/// A mission the in-process simulator (`shoal sim`, `sweep`, `bench`) can run: one
/// without external vehicles, which no simulator of shoal's moves.
pub fn in_process(m: &LoadedMission, command: &str) -> Result<(), String> {
    let ext = m.mission.external_ids();
    match ext.first() {
        None => Ok(()),
        Some(id) => Err(format!(
            "{}: vehicle.{id}.external: {} external (moved by {} own autopilot, behind a bridge), which {command} cannot simulate: run the mission with `shoal up`, or remove `external` to simulate {}",
            m.path.display(),
            ext.join(", "),
            if ext.len() == 1 { "its" } else { "their" },
            if ext.len() == 1 { "it" } else { "them" },
        )),
    }
}

/// The key file in use: `--key` if given, else the mission's `link.key_file` resolved
/// against the mission file's folder.
pub fn key_path(m: &LoadedMission, key_override: Option<&Path>) -> Option<PathBuf> {
    key_override.map(Path::to_path_buf).or_else(|| {
        m.mission
            .link
            .key_file
            .as_ref()
            .map(|k| m.path.parent().unwrap_or_else(|| Path::new(".")).join(k))
    })
}

/// The codec for this mission and run epoch. Without a key frames carry no tag and the
/// second value says so; a key file that cannot be read or parsed is bad input.
pub fn codec_for(
    m: &LoadedMission,
    key_override: Option<&Path>,
    epoch: u64,
) -> Result<(Codec, Option<String>), String> {
    let Some(path) = key_path(m, key_override) else {
        return Ok((
            Codec::new(None).extended(m.mission.extended_frames()),
            Some(format!(
                "{}: no link.key_file and no --key: frames carry no authentication tag, so any \
                 modem in range can inject states",
                m.path.display()
            )),
        ));
    };
    let field = if key_override.is_some() {
        "--key"
    } else {
        "link.key_file"
    };
    let text = std::fs::read_to_string(&path).map_err(|e| {
        format!(
            "{}: {field}: cannot read {}: {e}",
            m.path.display(),
            path.display()
        )
    })?;
    let fleet = FleetKey::parse(&text)
        .map_err(|e| format!("{}: {field}: {}: {e}", m.path.display(), path.display()))?;
    Ok((
        Codec::new(Some(LinkKey::derive(&fleet, &m.text, epoch)))
            .extended(m.mission.extended_frames()),
        None,
    ))
}

/// Applies the real modem's key policy ([`check_modem_key`]) to the key file in use:
/// its contents and its permission bits. The reason is bad input, with the file names.
pub fn check_real_modem_key(m: &LoadedMission, key_override: Option<&Path>) -> Result<(), String> {
    use std::os::unix::fs::PermissionsExt;
    let mission = m.path.display();
    let Some(path) = key_path(m, key_override) else {
        return check_modem_key(None).map_err(|e| format!("{mission}: --link serial: {e}"));
    };
    let read = |e: std::io::Error| format!("{mission}: cannot read {}: {e}", path.display());
    let mode = std::fs::metadata(&path).map_err(read)?.permissions().mode();
    let text = std::fs::read_to_string(&path).map_err(read)?;
    let fleet =
        FleetKey::parse(&text).map_err(|e| format!("{mission}: {}: {e}", path.display()))?;
    check_modem_key(Some((&fleet, mode)))
        .map_err(|e| format!("{mission}: --link serial: {}: {e}", path.display()))
}
