"""Minimal Python client for `wdrq-host serve`, using only the iceoryx2 0.10 Python bindings.

    pip install iceoryx2==0.10.0
    python wdrq_client.py wdrq/policy -8 -8 6 5 -3.5 0 3.5 0

It mirrors the wire contract in runtime-host/README.md: two ctypes structures with the
documented type names, the request-response service, and the wake event service that must be
notified after every request (servers in `hybrid` or `event` mode sleep on it).
"""

import ctypes
import sys
import time

import iceoryx2 as iox2


class ActionRequest(ctypes.Structure):
    """48 bytes, alignment 8."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("state", ctypes.c_float * 8),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "wdrq::ActionRequest.v1"


class ActionResponse(ctypes.Structure):
    """72 bytes, alignment 8."""

    _fields_ = [
        ("sequence", ctypes.c_uint64),
        ("status", ctypes.c_uint32),
        ("action", ctypes.c_uint32),
        ("action_vector", ctypes.c_float * 2),
        ("q", ctypes.c_float * 9),
        ("model_id", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("clamps", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "wdrq::ActionResponse.v1"


def query(service_name: str, state: list, flags: int = 0, timeout_s: float = 1.0):
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = (
        node.service_builder(iox2.ServiceName.new(service_name))
        .request_response(ActionRequest, ActionResponse)
        .open()
    )
    wake = node.service_builder(iox2.ServiceName.new(service_name + "/wake")).event().open()
    client = service.client_builder().create()
    notifier = wake.notifier_builder().create()

    request = ActionRequest(sequence=1, state=(ctypes.c_float * 8)(*state), flags=flags)
    pending = client.loan_uninit().write_payload(request).send()
    notifier.notify()  # wakes a parked server; only an atomic when it is busy-polling
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        response = pending.receive()
        if response is not None:
            return response.payload().contents
        if not pending.is_connected():
            raise RuntimeError("the server went away")
    raise TimeoutError("no response")


if __name__ == "__main__":
    r = query(sys.argv[1], [float(v) for v in sys.argv[2:10]])
    print(
        f"status {r.status} action {r.action} vector ({r.action_vector[0]:.4f}, "
        f"{r.action_vector[1]:.4f}) model {r.model_id:#010x} q {list(r.q)}"
    )
