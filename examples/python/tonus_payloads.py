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
"""

import ctypes

import iceoryx2 as iox2

MAX_JOINTS = 8
Joints = ctypes.c_double * MAX_JOINTS

# Topic names (iceoryx2 service names) inside a trainer's namespace.
STATE = "tonus/state"
COMMAND = "tonus/command"
REFERENCE = "tonus/reference"

# The attributes every tonus publish-subscribe service is created with; an
# opener must not ask for more. subscriber_max_buffer_size is 256 on the
# recorded topics (state, command, reference), 1 elsewhere.
SERVICE = {
    "history_size": 1,
    "subscriber_max_borrowed_samples": 1,
    "max_publishers": 4,
    "max_subscribers": 16,
    "max_nodes": 24,
}
RECORDED_BUFFER = 256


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
    ]

    @staticmethod
    def type_name():
        return "tonus::DeviceState.2"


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
    """A latest-value subscriber on an existing tonus topic."""
    service = (
        node.service_builder(iox2.ServiceName.new(topic))
        .publish_subscribe(payload)
        .history_size(SERVICE["history_size"])
        .subscriber_max_buffer_size(
            RECORDED_BUFFER if topic in (STATE, COMMAND, REFERENCE) else 1
        )
        .subscriber_max_borrowed_samples(SERVICE["subscriber_max_borrowed_samples"])
        .max_publishers(SERVICE["max_publishers"])
        .max_subscribers(SERVICE["max_subscribers"])
        .max_nodes(SERVICE["max_nodes"])
        .enable_safe_overflow(True)
        .open()
    )
    return service.subscriber_builder().buffer_size(1).create()


def latest(sub):
    """The newest value received since the last call (a copy), or None."""
    newest = None
    while True:
        sample = sub.receive()
        if sample is None:
            return newest
        newest = type(sample.payload().contents).from_buffer_copy(sample.payload().contents)
        sample.delete()
