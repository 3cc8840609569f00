//! What the protocol has to tell: phase changes, warnings and a watchdog stop, each with a level.

/// How much an [`Event`] matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    /// A phase or stage change, or a note.
    Info,
    /// Something looks wrong but the run goes on.
    Warning,
    /// The run stopped.
    Error,
}

/// A message for the terminal and the recording's event log.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Event {
    /// How much it matters.
    pub level: Level,
    /// The message as shown.
    pub text: String,
}

impl Event {
    /// An [`Level::Info`] event.
    pub fn info(text: impl Into<String>) -> Self {
        Self {
            level: Level::Info,
            text: text.into(),
        }
    }

    /// A [`Level::Warning`] event.
    pub fn warning(text: impl Into<String>) -> Self {
        Self {
            level: Level::Warning,
            text: text.into(),
        }
    }

    /// A [`Level::Error`] event.
    pub fn error(text: impl Into<String>) -> Self {
        Self {
            level: Level::Error,
            text: text.into(),
        }
    }
}

impl std::fmt::Display for Event {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}
