//! The CiA 402 drive state machine (IEC 61800-7-201), as a pure core: the
//! statusword (0x6041) read as a state, the controlword (0x6040) written
//! as a command, and the transitions between them, numbered as the
//! standard numbers them. The master ([`crate::master`]) asks [`toward`]
//! which command brings a drive closer to the state it wants; the
//! simulated drive applies [`State::next`] to every controlword it gets.
//!
//! Statusword bits: 0 ready to switch on, 1 switched on, 2 operation
//! enabled, 3 fault, 4 voltage enabled, 5 quick stop (0: active), 6 switch
//! on disabled, 7 warning. Controlword bits: 0 switch on, 1 enable voltage,
//! 2 quick stop (0: active), 3 enable operation, 7 fault reset (on its
//! rising edge).
//!
//! ```
//! use tonus_canopen::cia402::{Command, State, toward};
//! assert_eq!(State::from_statusword(0x0237), Some(State::OperationEnabled));
//! assert_eq!(toward(State::SwitchOnDisabled, State::OperationEnabled), Some(Command::Shutdown));
//! assert_eq!(Command::Shutdown.controlword(), 0x0006);
//! ```

/// A state of the drive's power stage.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// Initialising: the drive answers nothing yet.
    NotReadyToSwitchOn,
    /// Initialised, power stage off; the state a drive waits in.
    SwitchOnDisabled,
    /// Ready for power: high voltage may be on, the stage off.
    ReadyToSwitchOn,
    /// The power stage on, the motor not energised.
    SwitchedOn,
    /// The motor follows its set-points.
    OperationEnabled,
    /// Braking along the quick-stop ramp, then (as tonus configures it)
    /// to switch on disabled.
    QuickStopActive,
    /// A fault is being reacted to (the stage going off).
    FaultReactionActive,
    /// Off after a fault, until a fault reset.
    Fault,
}

/// A command the controlword carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// To ready to switch on (transitions 2, 6, 8).
    Shutdown,
    /// To switched on (3), or back to it from operation enabled (5).
    SwitchOn,
    /// Switch on and enable operation (3 then 4 in one word).
    EnableOperation,
    /// To switch on disabled (7, 9, 10, 12).
    DisableVoltage,
    /// To quick stop active (11), or switch on disabled from below (7, 10).
    QuickStop,
    /// Out of fault, to switch on disabled (15): bit 7 rising.
    FaultReset,
}

impl Command {
    /// The controlword that carries it (the mode-specific bits 4-6, 8 zero).
    pub fn controlword(self) -> u16 {
        match self {
            Command::Shutdown => 0x0006,
            Command::SwitchOn => 0x0007,
            Command::EnableOperation => 0x000F,
            Command::DisableVoltage => 0x0000,
            Command::QuickStop => 0x0002,
            Command::FaultReset => 0x0080,
        }
    }

    /// The command a controlword carries, given the one before it (a fault
    /// reset is bit 7's rising edge; held high, it commands nothing).
    pub fn from_controlword(word: u16, previous: u16) -> Option<Command> {
        if word & 0x0080 != 0 {
            return (previous & 0x0080 == 0).then_some(Command::FaultReset);
        }
        // Bits 3..0: enable operation, quick stop (low active), enable
        // voltage, switch on.
        Some(match word & 0x000F {
            w if w & 0b0010 == 0 => Command::DisableVoltage,
            w if w & 0b0100 == 0 => Command::QuickStop,
            0b0110 | 0b1110 => Command::Shutdown,
            0b0111 => Command::SwitchOn,
            0b1111 => Command::EnableOperation,
            _ => return None,
        })
    }
}

impl State {
    /// Reads a statusword (the standard's masks: 0x4F, and 0x6F where the
    /// quick-stop bit tells two states apart). None: no state has it.
    pub fn from_statusword(word: u16) -> Option<State> {
        Some(match (word & 0x4F, word & 0x6F) {
            (0x00, _) => State::NotReadyToSwitchOn,
            (0x40, _) => State::SwitchOnDisabled,
            (_, 0x21) => State::ReadyToSwitchOn,
            (_, 0x23) => State::SwitchedOn,
            (_, 0x27) => State::OperationEnabled,
            (_, 0x07) => State::QuickStopActive,
            (0x0F, _) => State::FaultReactionActive,
            (0x08, _) => State::Fault,
            _ => return None,
        })
    }

    /// The statusword's state bits (0-3, 5, 6) for this state, with voltage
    /// enabled (bit 4) wherever the stage may be powered.
    pub fn statusword(self) -> u16 {
        match self {
            State::NotReadyToSwitchOn => 0x0000,
            State::SwitchOnDisabled => 0x0040,
            State::ReadyToSwitchOn => 0x0031,
            State::SwitchedOn => 0x0033,
            State::OperationEnabled => 0x0037,
            State::QuickStopActive => 0x0017,
            State::FaultReactionActive => 0x001F,
            State::Fault => 0x0018,
        }
    }

    /// Whether the motor is energised (its set-points act).
    pub fn energised(self) -> bool {
        matches!(self, State::OperationEnabled | State::QuickStopActive)
    }

    /// The state `command` takes this one to, with the transition's number;
    /// None: the command does nothing here.
    pub fn next(self, command: Command) -> Option<(State, u8)> {
        use Command as C;
        use State as S;
        Some(match (self, command) {
            (S::SwitchOnDisabled, C::Shutdown) => (S::ReadyToSwitchOn, 2),
            (S::ReadyToSwitchOn, C::SwitchOn) => (S::SwitchedOn, 3),
            // One word that switches on and enables: 3, and 4 at once.
            (S::ReadyToSwitchOn, C::EnableOperation) => (S::OperationEnabled, 4),
            (S::SwitchedOn, C::EnableOperation) => (S::OperationEnabled, 4),
            (S::OperationEnabled, C::SwitchOn) => (S::SwitchedOn, 5),
            (S::SwitchedOn, C::Shutdown) => (S::ReadyToSwitchOn, 6),
            (S::ReadyToSwitchOn, C::QuickStop | C::DisableVoltage) => (S::SwitchOnDisabled, 7),
            (S::OperationEnabled, C::Shutdown) => (S::ReadyToSwitchOn, 8),
            (S::OperationEnabled, C::DisableVoltage) => (S::SwitchOnDisabled, 9),
            (S::SwitchedOn, C::QuickStop | C::DisableVoltage) => (S::SwitchOnDisabled, 10),
            (S::OperationEnabled, C::QuickStop) => (S::QuickStopActive, 11),
            (S::QuickStopActive, C::DisableVoltage) => (S::SwitchOnDisabled, 12),
            (S::Fault, C::FaultReset) => (S::SwitchOnDisabled, 15),
            _ => return None,
        })
    }

    /// Where the drive goes by itself: 0-1 after initialising, 12 once a
    /// quick stop has braked (quick-stop option code 2), 14 once a fault's
    /// reaction is over.
    pub fn settle(self) -> Option<(State, u8)> {
        match self {
            State::NotReadyToSwitchOn => Some((State::SwitchOnDisabled, 1)),
            State::QuickStopActive => Some((State::SwitchOnDisabled, 12)),
            State::FaultReactionActive => Some((State::Fault, 14)),
            _ => None,
        }
    }

    /// A fault in any state: transition 13.
    pub fn fault(self) -> (State, u8) {
        match self {
            State::Fault => (State::Fault, 14),
            _ => (State::FaultReactionActive, 13),
        }
    }
}

/// The command a master sends to bring a drive in `now` closer to `want`
/// (operation enabled, or switch on disabled to stop it); None: there, or
/// waiting for the drive (initialising, reacting to a fault).
pub fn toward(now: State, want: State) -> Option<Command> {
    use State as S;
    if now == want {
        return None;
    }
    match want {
        S::OperationEnabled => match now {
            S::SwitchOnDisabled => Some(Command::Shutdown),
            S::ReadyToSwitchOn | S::SwitchedOn => Some(Command::EnableOperation),
            S::Fault => Some(Command::FaultReset),
            // Braking: wait for switch on disabled, then start again.
            _ => None,
        },
        _ => match now {
            S::ReadyToSwitchOn | S::SwitchedOn | S::OperationEnabled => {
                Some(Command::DisableVoltage)
            }
            _ => None,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Command as C;
    use State as S;

    /// Each state's statusword as the standard's table writes it
    /// (x: either), filled in by hand with the other bits as a drive sets
    /// them: bit 9 remote (0x0200), bit 4 voltage enabled.
    #[test]
    fn statuswords_read_as_the_standard_tabulates_them() {
        for (word, state) in [
            // xxxx xxxx x0xx 0000
            (0b0000_0010_0000_0000, S::NotReadyToSwitchOn),
            // xxxx xxxx x1xx 0000: 0x0240, and with quick-stop bit set 0x0260
            (0b0000_0010_0100_0000, S::SwitchOnDisabled),
            (0b0000_0010_0110_0000, S::SwitchOnDisabled),
            // xxxx xxxx x01x 0001: 0x0221, 0x0231
            (0b0000_0010_0010_0001, S::ReadyToSwitchOn),
            (0b0000_0010_0011_0001, S::ReadyToSwitchOn),
            // xxxx xxxx x01x 0011: 0x0233
            (0b0000_0010_0011_0011, S::SwitchedOn),
            // xxxx xxxx x01x 0111: 0x0237, with target reached 0x0637
            (0b0000_0010_0011_0111, S::OperationEnabled),
            (0b0000_0110_0011_0111, S::OperationEnabled),
            // xxxx xxxx x00x 0111: 0x0217
            (0b0000_0010_0001_0111, S::QuickStopActive),
            // xxxx xxxx x0xx 1111: 0x021F, 0x023F
            (0b0000_0010_0001_1111, S::FaultReactionActive),
            (0b0000_0010_0011_1111, S::FaultReactionActive),
            // xxxx xxxx x0xx 1000: 0x0218, 0x0238 (warning bit 7: 0x02B8)
            (0b0000_0010_0001_1000, S::Fault),
            (0b0000_0010_1011_1000, S::Fault),
        ] {
            assert_eq!(State::from_statusword(word), Some(state), "{word:#06x}");
        }
        // x1xx with low bits set is no state (switch on disabled has 0000).
        assert_eq!(State::from_statusword(0x0041), None);
        assert_eq!(State::from_statusword(0x0003), None);
    }

    #[test]
    fn each_state_writes_a_statusword_that_reads_back_as_it() {
        for s in [
            S::NotReadyToSwitchOn,
            S::SwitchOnDisabled,
            S::ReadyToSwitchOn,
            S::SwitchedOn,
            S::OperationEnabled,
            S::QuickStopActive,
            S::FaultReactionActive,
            S::Fault,
        ] {
            assert_eq!(State::from_statusword(s.statusword()), Some(s));
        }
    }

    /// The controlword's commands (bits 7, 3, 2, 1, 0), by hand:
    /// shutdown 0xxx x110, switch on 0xxx x111, enable 0xxx 1111, disable
    /// voltage 0xxx xx0x, quick stop 0xxx x01x, fault reset 0 -> 1 of bit 7.
    #[test]
    fn controlwords_carry_the_standards_commands() {
        assert_eq!(C::Shutdown.controlword(), 0b0000_0110);
        assert_eq!(C::SwitchOn.controlword(), 0b0000_0111);
        assert_eq!(C::EnableOperation.controlword(), 0b0000_1111);
        assert_eq!(C::DisableVoltage.controlword(), 0b0000_0000);
        assert_eq!(C::QuickStop.controlword(), 0b0000_0010);
        assert_eq!(C::FaultReset.controlword(), 0b1000_0000);
        for (word, previous, command) in [
            (0b0000_0110, 0, Some(C::Shutdown)),
            (0b0000_1110, 0, Some(C::Shutdown)),
            (0b0000_0111, 0, Some(C::SwitchOn)),
            (0b0000_1111, 0, Some(C::EnableOperation)),
            // Mode bits (4-6: new set-point, halt 8) change nothing.
            (0b0001_1111, 0, Some(C::EnableOperation)),
            (0b0000_0000, 0, Some(C::DisableVoltage)),
            (0b0000_1101, 0, Some(C::DisableVoltage)),
            (0b0000_0010, 0, Some(C::QuickStop)),
            (0b0000_1011, 0, Some(C::QuickStop)),
            (0b1000_0000, 0b0000_0000, Some(C::FaultReset)),
            // Held high: no second reset.
            (0b1000_0000, 0b1000_0000, None),
            // Switch on without enable voltage's pattern x110/x111: 0101 is
            // disable voltage (bit 1 low).
            (0b0000_0101, 0, Some(C::DisableVoltage)),
        ] {
            assert_eq!(
                Command::from_controlword(word, previous),
                command,
                "{word:#06x} after {previous:#06x}"
            );
        }
    }

    /// Every transition of the standard's diagram that a command makes,
    /// with its number.
    #[test]
    fn every_transition_by_its_number() {
        for (from, command, to, number) in [
            (S::SwitchOnDisabled, C::Shutdown, S::ReadyToSwitchOn, 2),
            (S::ReadyToSwitchOn, C::SwitchOn, S::SwitchedOn, 3),
            (S::SwitchedOn, C::EnableOperation, S::OperationEnabled, 4),
            (
                S::ReadyToSwitchOn,
                C::EnableOperation,
                S::OperationEnabled,
                4,
            ),
            (S::OperationEnabled, C::SwitchOn, S::SwitchedOn, 5),
            (S::SwitchedOn, C::Shutdown, S::ReadyToSwitchOn, 6),
            (S::ReadyToSwitchOn, C::QuickStop, S::SwitchOnDisabled, 7),
            (
                S::ReadyToSwitchOn,
                C::DisableVoltage,
                S::SwitchOnDisabled,
                7,
            ),
            (S::OperationEnabled, C::Shutdown, S::ReadyToSwitchOn, 8),
            (
                S::OperationEnabled,
                C::DisableVoltage,
                S::SwitchOnDisabled,
                9,
            ),
            (S::SwitchedOn, C::DisableVoltage, S::SwitchOnDisabled, 10),
            (S::SwitchedOn, C::QuickStop, S::SwitchOnDisabled, 10),
            (S::OperationEnabled, C::QuickStop, S::QuickStopActive, 11),
            (
                S::QuickStopActive,
                C::DisableVoltage,
                S::SwitchOnDisabled,
                12,
            ),
            (S::Fault, C::FaultReset, S::SwitchOnDisabled, 15),
        ] {
            assert_eq!(
                from.next(command),
                Some((to, number)),
                "{from:?} {command:?}"
            );
        }
        // What a drive does by itself: 1, 12, 14; and 13 from anywhere.
        assert_eq!(
            S::NotReadyToSwitchOn.settle(),
            Some((S::SwitchOnDisabled, 1))
        );
        assert_eq!(S::QuickStopActive.settle(), Some((S::SwitchOnDisabled, 12)));
        assert_eq!(S::FaultReactionActive.settle(), Some((S::Fault, 14)));
        assert_eq!(S::OperationEnabled.fault(), (S::FaultReactionActive, 13));
        assert_eq!(S::SwitchOnDisabled.fault(), (S::FaultReactionActive, 13));
        // Commands that do nothing where they are.
        assert_eq!(S::Fault.next(C::EnableOperation), None);
        assert_eq!(S::SwitchOnDisabled.next(C::EnableOperation), None);
        assert_eq!(S::FaultReactionActive.next(C::FaultReset), None);
    }

    /// From every state, the master's commands reach operation enabled, and
    /// from every state it can stop, switch on disabled.
    #[test]
    fn the_master_walks_every_state_to_what_it_wants() {
        for start in [
            S::SwitchOnDisabled,
            S::ReadyToSwitchOn,
            S::SwitchedOn,
            S::OperationEnabled,
            S::QuickStopActive,
            S::Fault,
        ] {
            for want in [S::OperationEnabled, S::SwitchOnDisabled] {
                let mut s = start;
                let mut path = vec![s];
                for _ in 0..6 {
                    s = match toward(s, want) {
                        Some(c) => s.next(c).map_or(s, |n| n.0),
                        None => s.settle().map_or(s, |n| n.0),
                    };
                    path.push(s);
                }
                // A faulted drive asked to stop stays in fault: off too.
                let there = s == want || (start == S::Fault && want == S::SwitchOnDisabled);
                assert!(there, "{start:?} toward {want:?}: {path:?}");
                assert_eq!(s.energised(), want.energised());
            }
        }
        assert_eq!(toward(S::OperationEnabled, S::OperationEnabled), None);
        assert_eq!(toward(S::FaultReactionActive, S::OperationEnabled), None);
    }
}
