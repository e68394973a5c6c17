"""A bounded service call for the node tests (the executor spins elsewhere)."""

import threading
from typing import Any


def call_service(client: Any, name: str, request: Any, timeout: float) -> Any:
    """Wait for service ``name``, call it and return the response.

    Args:
        client: an rclpy client whose node an executor spins in another thread.
        name: the service's name (for the failure messages).
        request: the request message.
        timeout: bound [s] of the wait for the service and, again, for the response.

    Raises:
        AssertionError: the service is not available, or it did not answer in time.
    """
    assert client.wait_for_service(timeout_sec=timeout), f'{name} not available'
    done = threading.Event()
    future = client.call_async(request)
    future.add_done_callback(lambda _: done.set())
    assert done.wait(timeout), f'{name}: no response within {timeout} s'
    return future.result()
