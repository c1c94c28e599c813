"""Why an input was refused.

Sensor models raise ``InputRejected`` with a short machine-readable ``reason`` (it becomes a
``/diagnostics`` counter key) and a human sentence (it becomes the throttled log line). The node
drops that one message and carries on; nothing else in the core raises for bad sensor data.
"""


class InputRejected(ValueError):
    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail
