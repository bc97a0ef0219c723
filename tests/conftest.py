"""Suite-wide collection order."""

from __future__ import annotations


def pytest_collection_modifyitems(config, items):
    # Files with end-to-end (``slow``) tests run first, each file's tests kept together and in order: scripts/test.sh
    # hands whole files to two pytest-xdist workers in this order (``--dist loadfile --no-loadscope-reorder``), and a
    # minute-long test collected last leaves one worker running it while the other has nothing left.
    end_to_end = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in end_to_end)
