"""The pure parts of foxglove_bridge: reading the SDK's overflow reports."""

from __future__ import annotations

import logging

from kr6_bringup_scripts.foxglove_bridge import SdkQueueMonitor

#: Where foxglove-sdk's Rust log lines arrive in Python logging (``tracing`` target).
SDK_LOGGER = "foxglove.websocket.connected_client.send_lossy"


def test_each_overflow_report_counts_once_for_its_client_address():
    seen: list[str] = []
    monitor = SdkQueueMonitor(seen.append)
    logger = logging.getLogger(SDK_LOGGER)
    logger.addHandler(monitor)
    old_level = logger.level
    logger.setLevel(logging.INFO)
    try:
        for line in ("outbox for client 127.0.0.1:40001 full",
                     "Registered client 127.0.0.1:40002",
                     "outbox for client [::1]:40003 full",
                     "outbox for client 127.0.0.1:40001 full"):
            logger.info(line)
    finally:
        logger.removeHandler(monitor)
        logger.setLevel(old_level)
    assert monitor.reports == {"127.0.0.1:40001": 2, "[::1]:40003": 1}
    assert seen == ["127.0.0.1:40001", "[::1]:40003", "127.0.0.1:40001"]
