"""The payloads tonus publishes, as ctypes structures, and how its services
are configured: what a client in another language needs to read a running
trainer through iceoryx2.

The layouts mirror runtime/messages/src/lib.rs (#[repr(C)]); the test
tests/python_client.rs checks every size and field offset against the Rust
definitions. Units are SI. A joint field (position, velocity, spring_effort)
carries its joint's units: rad, rad/s, N·m on a revolute joint, m, m/s, N on
a prismatic one (the trainer's profile says which); every other name says
its unit (time_ns).

Namespaces: trainer ID of a session started with namespace base BASE (default
"tonus") lives under the iceoryx2 config prefix BASE + "." + ID + ".".

Groups: the loop publishes one sample per execution group and direction. The
states of every trainer of a group are one sample of the topic STATE, a slice
of DeviceState (slot i: the group's trainer i) behind a GroupHeader (bit i of
`written`: slot i holds a value), in the namespace of the group's first
trainer (its leader). A trainer's driver says where its values are in the
trainer's own namespace, on SEAT (a Seat: the leader's id, the slot, the
group's size). A trainer isolated in its own group is a group of one, in its
own namespace. `open_group` and `latest_slot` below read one trainer so.
"""

import ctypes

import iceoryx2 as iox2

MAX_JOINTS = 8
Joints = ctypes.c_double * MAX_JOINTS

# Topic names (iceoryx2 service names). The group topics live in the group
# leader's namespace, SEAT in each trainer's own.
STATE = "tonus/group/state"
COMMAND = "tonus/group/command"
REFERENCE = "tonus/group/reference"
SEAT = "tonus/seat"

# The attributes every tonus publish-subscribe service is created with; an
# opener must not ask for more. A group topic of a group of SIZE admits
# SIZE - 1 subscribers and nodes more (each trainer's recorder), and its
# buffer is group_depth(SIZE) and its subscribers may borrow 2 samples (this
# reader asks for 1); every other topic's buffer is 1.
SERVICE = {
    "history_size": 1,
    "subscriber_max_borrowed_samples": 1,
    "max_publishers": 4,
    "max_subscribers": 16,
    "max_nodes": 24,
}
RECORD_DEPTH = 256


def group_depth(size):
    """The buffer a group topic of a group of `size` is created with."""
    size = max(size, 1)
    return max(32, RECORD_DEPTH * SERVICE["max_subscribers"] // (SERVICE["max_subscribers"] + size - 1))


class GroupHeader(ctypes.Structure):
    """tonus::GroupHeader, the user header of every group sample."""

    _fields_ = [("written", ctypes.c_uint64)]

    @staticmethod
    def type_name():
        return "tonus::GroupHeader"


class Seat(ctypes.Structure):
    """tonus::Seat, where a trainer's values are in its group's samples."""

    _fields_ = [
        ("leader", ctypes.c_char * 32),
        ("slot", ctypes.c_uint32),
        ("size", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name():
        return "tonus::Seat"


class DeviceState(ctypes.Structure):
    """tonus::DeviceState, driver -> controller and behaviour host, every cycle."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("time_ns", ctypes.c_uint64),
        ("publish_mono_ns", ctypes.c_uint64),
        ("joints", ctypes.c_uint32),
        ("driver_state", ctypes.c_uint32),
        ("position", Joints),
        ("velocity", Joints),
        ("acceleration", Joints),
        ("motor_position", Joints),
        ("motor_velocity", Joints),
        ("spring_effort", Joints),
        ("interaction_effort", Joints),
        ("applied_effort", Joints),
        ("control_seq", ctypes.c_uint64),
        ("control_mono_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name():
        return "tonus::DeviceState.3"


class MotorCommand(ctypes.Structure):
    """tonus::MotorCommand, controller -> driver, every cycle."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("state_seq", ctypes.c_uint64),
        ("ref_seq", ctypes.c_uint64),
        ("publish_mono_ns", ctypes.c_uint64),
        ("joints", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("mode", ctypes.c_uint32 * MAX_JOINTS),
        ("effort", Joints),
        ("velocity", Joints),
        ("position", Joints),
        ("desired_effort", Joints),
        ("estimated_effort", Joints),
        ("behaviour_energy_j", Joints),
        ("added_damping", Joints),
    ]

    @staticmethod
    def type_name():
        return "tonus::MotorCommand.2"


def open_trainer(trainer, base="tonus"):
    """A node in trainer `trainer`'s namespace."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(f"{base}.{trainer}.")
    return (
        iox2.NodeBuilder.new()
        .config(config)
        .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
        .create(iox2.ServiceType.Ipc)
    )


def subscriber(node, topic, payload):
    """A latest-value subscriber on an existing tonus topic of one trainer (SEAT)."""
    service = (
        node.service_builder(iox2.ServiceName.new(topic))
        .publish_subscribe(payload)
        .history_size(SERVICE["history_size"])
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(SERVICE["subscriber_max_borrowed_samples"])
        .max_publishers(SERVICE["max_publishers"])
        .max_subscribers(SERVICE["max_subscribers"])
        .max_nodes(SERVICE["max_nodes"])
        .enable_safe_overflow(True)
        .open()
    )
    return service.subscriber_builder().buffer_size(1).create()


def group_subscriber(node, topic, payload, size):
    """A latest-value subscriber on an existing group topic of a group of `size`
    (`node` in the group leader's namespace)."""
    service = (
        node.service_builder(iox2.ServiceName.new(topic))
        .publish_subscribe(iox2.Slice[payload])
        .user_header(GroupHeader)
        .history_size(SERVICE["history_size"])
        .subscriber_max_buffer_size(group_depth(size))
        .subscriber_max_borrowed_samples(SERVICE["subscriber_max_borrowed_samples"])
        .max_publishers(SERVICE["max_publishers"])
        .max_subscribers(SERVICE["max_subscribers"] + size - 1)
        .max_nodes(SERVICE["max_nodes"] + size - 1)
        .enable_safe_overflow(True)
        .open()
    )
    return service.subscriber_builder().buffer_size(1).create()


def latest_slot(sub, slot):
    """Slot `slot` of the newest group sample received since the last call
    that holds it written (a copy of that slot alone), or None."""
    newest = None
    while True:
        sample = sub.receive()
        if sample is None:
            return newest
        if sample.user_header().contents.written & (1 << slot):
            values = sample.payload()
            newest = values.contained_type.from_buffer_copy(values[slot])
        sample.delete()


def latest(sub):
    """The newest value received since the last call (a copy), or None."""
    newest = None
    while True:
        sample = sub.receive()
        if sample is None:
            return newest
        newest = type(sample.payload().contents).from_buffer_copy(sample.payload().contents)
        sample.delete()
