//! The one `Action` enum of the review UI and the keymap that binds keys to it: documented
//! defaults, overridable from a TOML file (`[keys] confirm = "c"`, several keys as a list).
//! Unknown action names or key names are load-time errors with a suggestion.
use crate::error::{Error, Result};
use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::collections::BTreeMap;
use std::path::Path;

/// Everything the operator can ask for. Modes (menus, move, draw) interpret the same actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Action {
    Next,
    Prev,
    NextUnreviewed,
    Confirm,
    ConfirmVisible,
    Reject,
    Relabel,
    EditAttributes,
    Move,
    MoveVertex,
    Merge,
    Extend,
    Split,
    Delete,
    Add,
    Undo,
    Redo,
    Jump,
    Layers,
    Shading,
    Centre,
    ZoomIn,
    ZoomOut,
    Up,
    Down,
    Left,
    Right,
    StepUp,
    StepDown,
    ToggleSnap,
    ToggleFrame,
    SwitchEnd,
    Accept,
    Cancel,
    Help,
    Quit,
}

/// (action, config name, what it does, default keys)
pub const ACTIONS: &[(Action, &str, &str, &[&str])] = &[
    (Action::Next, "next", "next in the queue", &["n"]),
    (Action::Prev, "prev", "previous in the queue", &["p"]),
    (Action::NextUnreviewed, "next_unreviewed", "next still to review", &["N"]),
    (Action::Confirm, "confirm", "confirm the feature", &["c"]),
    (Action::ConfirmVisible, "confirm_visible", "confirm layer in view", &["C"]),
    (Action::Reject, "reject", "reject the feature", &["x"]),
    (Action::Relabel, "relabel", "re-label (class menu)", &["r"]),
    (Action::EditAttributes, "edit", "attributes: style, colour…", &["a"]),
    (Action::Move, "move", "move feature (arrows)", &["m"]),
    (Action::MoveVertex, "move_vertex", "move one vertex", &["v"]),
    (Action::Merge, "merge", "merge with nearest fragment", &["M"]),
    (Action::Extend, "extend", "extend line across a gap", &["e"]),
    (Action::Split, "split", "split line at its middle", &["s"]),
    (Action::Delete, "delete", "delete the feature", &["D"]),
    (Action::Add, "add", "add: draw a box", &["A"]),
    (Action::Undo, "undo", "undo the last action", &["u"]),
    (Action::Redo, "redo", "redo", &["ctrl-r"]),
    (Action::Jump, "jump", "jump to a feature id", &["g"]),
    (Action::Layers, "layers", "layer toggles", &["L"]),
    (Action::Shading, "shading", "intensity / height", &["i"]),
    (Action::Centre, "centre", "centre on the feature", &["."]),
    (Action::ZoomIn, "zoom_in", "zoom in", &["+", "="]),
    (Action::ZoomOut, "zoom_out", "zoom out", &["-"]),
    (Action::Up, "up", "pan / move / menu up", &["up", "k"]),
    (Action::Down, "down", "pan / move / menu down", &["down", "j"]),
    (Action::Left, "left", "pan / move left", &["left", "h"]),
    (Action::Right, "right", "pan / move right", &["right", "l"]),
    (Action::StepUp, "step_up", "larger move step", &["]"]),
    (Action::StepDown, "step_down", "smaller move step", &["["]),
    (Action::ToggleSnap, "snap", "snapping on / off", &["S"]),
    (Action::ToggleFrame, "frame", "grid / lane-aligned moves", &["t"]),
    (Action::SwitchEnd, "switch", "next vertex / other end", &["tab"]),
    (Action::Accept, "accept", "commit / choose", &["enter"]),
    (Action::Cancel, "cancel", "cancel", &["esc"]),
    (Action::Help, "help", "this help", &["?"]),
    (Action::Quit, "quit", "quit", &["q"]),
];

impl Action {
    pub fn name(self) -> &'static str {
        ACTIONS.iter().find(|a| a.0 == self).map_or("?", |a| a.1)
    }
    pub fn description(self) -> &'static str {
        ACTIONS.iter().find(|a| a.0 == self).map_or("?", |a| a.2)
    }
}

/// A key as the keymap stores it: code plus the Ctrl/Alt modifiers (Shift is in the character).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Key {
    pub code: KeyCodeKey,
    pub ctrl: bool,
    pub alt: bool,
}

/// The comparable part of a crossterm `KeyCode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum KeyCodeKey {
    Char(char),
    Up,
    Down,
    Left,
    Right,
    Enter,
    Esc,
    Tab,
    Backspace,
    F(u8),
}

impl Key {
    pub fn from_event(e: &KeyEvent) -> Option<Key> {
        let code = match e.code {
            KeyCode::Char(c) => KeyCodeKey::Char(c),
            KeyCode::Up => KeyCodeKey::Up,
            KeyCode::Down => KeyCodeKey::Down,
            KeyCode::Left => KeyCodeKey::Left,
            KeyCode::Right => KeyCodeKey::Right,
            KeyCode::Enter => KeyCodeKey::Enter,
            KeyCode::Esc => KeyCodeKey::Esc,
            KeyCode::Tab => KeyCodeKey::Tab,
            KeyCode::Backspace => KeyCodeKey::Backspace,
            KeyCode::F(n) => KeyCodeKey::F(n),
            _ => return None,
        };
        Some(Key {
            code,
            ctrl: e.modifiers.contains(KeyModifiers::CONTROL),
            alt: e.modifiers.contains(KeyModifiers::ALT),
        })
    }

    /// Parses `c`, `C`, `ctrl-r`, `alt-x`, `up`, `enter`, `esc`, `tab`, `space`, `f1`.
    pub fn parse(text: &str) -> std::result::Result<Key, String> {
        let mut ctrl = false;
        let mut alt = false;
        let mut rest = text;
        loop {
            let lower = rest.to_ascii_lowercase();
            if lower.starts_with("ctrl-") && rest.len() > 5 {
                ctrl = true;
                rest = &rest[5..];
            } else if lower.starts_with("alt-") && rest.len() > 4 {
                alt = true;
                rest = &rest[4..];
            } else {
                break;
            }
        }
        let code = match rest.to_ascii_lowercase().as_str() {
            "up" => KeyCodeKey::Up,
            "down" => KeyCodeKey::Down,
            "left" => KeyCodeKey::Left,
            "right" => KeyCodeKey::Right,
            "enter" | "return" => KeyCodeKey::Enter,
            "esc" | "escape" => KeyCodeKey::Esc,
            "tab" => KeyCodeKey::Tab,
            "backspace" => KeyCodeKey::Backspace,
            "space" => KeyCodeKey::Char(' '),
            l if l.len() > 1 && l.starts_with('f') && l[1..].parse::<u8>().is_ok() => {
                KeyCodeKey::F(l[1..].parse().unwrap_or(1))
            }
            _ => {
                let mut chars = rest.chars();
                match (chars.next(), chars.next()) {
                    (Some(c), None) => KeyCodeKey::Char(if ctrl { c.to_ascii_lowercase() } else { c }),
                    _ => {
                        return Err(format!(
                            "`{text}` is not a key (use a character, ctrl-x, up, enter, esc, tab, space, f1)"
                        ));
                    }
                }
            }
        };
        Ok(Key { code, ctrl, alt })
    }

    /// How the command bar and help show the key.
    pub fn label(&self) -> String {
        let base = match self.code {
            KeyCodeKey::Char(' ') => "space".to_string(),
            KeyCodeKey::Char(c) => c.to_string(),
            KeyCodeKey::Up => "↑".into(),
            KeyCodeKey::Down => "↓".into(),
            KeyCodeKey::Left => "←".into(),
            KeyCodeKey::Right => "→".into(),
            KeyCodeKey::Enter => "Enter".into(),
            KeyCodeKey::Esc => "Esc".into(),
            KeyCodeKey::Tab => "Tab".into(),
            KeyCodeKey::Backspace => "Bksp".into(),
            KeyCodeKey::F(n) => format!("F{n}"),
        };
        match (self.ctrl, self.alt) {
            (true, _) => format!("Ctrl-{base}"),
            (_, true) => format!("Alt-{base}"),
            _ => base,
        }
    }
}

/// Key → action, with the reverse for labels.
#[derive(Debug, Clone)]
pub struct Keymap {
    bindings: BTreeMap<Key, Action>,
}

impl Default for Keymap {
    fn default() -> Self {
        let mut bindings = BTreeMap::new();
        for (action, _, _, keys) in ACTIONS {
            for k in *keys {
                bindings.insert(Key::parse(k).expect("default keys parse"), *action);
            }
        }
        Keymap { bindings }
    }
}

impl Keymap {
    /// The defaults with the overrides of a TOML file: `[keys]` table of action = key or [keys].
    /// An overridden action loses its default keys.
    pub fn load(path: &Path) -> Result<Keymap> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(path, &text)
    }

    pub fn from_toml(path: &Path, text: &str) -> Result<Keymap> {
        let value: toml::Table = toml::from_str(text).map_err(|e| {
            let place = e.span().map(|s| line_col(text, s.start)).unwrap_or_else(|| "TOML".into());
            Error::input(path, place, e.message().to_string())
        })?;
        let mut map = Keymap::default();
        for (section, v) in &value {
            if section != "keys" {
                return Err(Error::input(path, format!("[{section}]"), "unknown table (the keymap has only [keys])"));
            }
            let Some(keys) = v.as_table() else {
                return Err(Error::input(path, "keys", "must be a table of action = \"key\""));
            };
            for (name, keyspec) in keys {
                let Some(&(action, ..)) = ACTIONS.iter().find(|a| a.1 == name) else {
                    let names: Vec<&str> = ACTIONS.iter().map(|a| a.1).collect();
                    let hint = crate::util::did_you_mean(name, &names)
                        .map(|s| format!(" (did you mean `{s}`?)"))
                        .unwrap_or_default();
                    return Err(Error::input(path, format!("keys.{name}"), format!("unknown action `{name}`{hint}")));
                };
                let list: Vec<String> = match keyspec {
                    toml::Value::String(s) => vec![s.clone()],
                    toml::Value::Array(a) => a.iter().filter_map(|x| x.as_str().map(str::to_string)).collect(),
                    _ => {
                        return Err(Error::input(
                            path,
                            format!("keys.{name}"),
                            "a key is a string or a list of strings",
                        ));
                    }
                };
                map.bindings.retain(|_, a| *a != action);
                for k in list {
                    let key = Key::parse(&k).map_err(|m| Error::input(path, format!("keys.{name}"), m))?;
                    if let Some(other) = map.bindings.insert(key, action)
                        && other != action
                        && keys.contains_key(other.name())
                    {
                        return Err(Error::input(
                            path,
                            format!("keys.{name}"),
                            format!("`{k}` is also bound to `{}`", other.name()),
                        ));
                    }
                }
            }
        }
        Ok(map)
    }

    pub fn action(&self, key: &Key) -> Option<Action> {
        self.bindings.get(key).copied()
    }

    /// The first key bound to `action`, for the command bar.
    pub fn key_label(&self, action: Action) -> String {
        let keys: Vec<String> = self.bindings.iter().filter(|(_, a)| **a == action).map(|(k, _)| k.label()).collect();
        if keys.is_empty() { "(unbound)".into() } else { keys.join("/") }
    }
}

fn line_col(text: &str, offset: usize) -> String {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    format!("{line}:{col}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_follow_the_documented_keys() {
        let m = Keymap::default();
        let k = |s: &str| m.action(&Key::parse(s).unwrap());
        assert_eq!(k("n"), Some(Action::Next));
        assert_eq!(k("c"), Some(Action::Confirm));
        assert_eq!(k("x"), Some(Action::Reject));
        assert_eq!(k("r"), Some(Action::Relabel));
        assert_eq!(k("u"), Some(Action::Undo));
        assert_eq!(k("ctrl-r"), Some(Action::Redo));
        assert_eq!(k("?"), Some(Action::Help));
        assert_eq!(k("q"), Some(Action::Quit));
    }

    #[test]
    fn a_keymap_file_overrides_and_rejects_unknown_names() {
        let p = Path::new("keys.toml");
        let m = Keymap::from_toml(p, "[keys]\nconfirm = [\"y\", \"space\"]\n").unwrap();
        assert_eq!(m.action(&Key::parse("y").unwrap()), Some(Action::Confirm));
        assert_eq!(m.action(&Key::parse("space").unwrap()), Some(Action::Confirm));
        assert_eq!(m.action(&Key::parse("c").unwrap()), None, "the default key is released");
        let e = Keymap::from_toml(p, "[keys]\nconfrim = \"y\"\n").unwrap_err().to_string();
        assert!(e.contains("keys.confrim") && e.contains("did you mean `confirm`"), "{e}");
        let e = Keymap::from_toml(p, "[keys]\nconfirm = \"nope\"\n").unwrap_err().to_string();
        assert!(e.contains("not a key"), "{e}");
        let e = Keymap::from_toml(p, "[keys\n").unwrap_err().to_string();
        assert!(e.starts_with("keys.toml: 1:"), "{e}");
    }
}
