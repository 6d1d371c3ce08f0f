"""The Rerun layer: recordings of runs, live views, the bundled viewer, screenshots.

What it is: everything that writes or opens ``.rrd`` files. ``record`` (finished runs),
``blueprints`` (layouts), ``live`` (live streams and the plant wrapper that feeds them) and
``screenshot`` import Rerun; ``geometry`` (numpy only) and ``viewer`` (the bundled viewer binary)
do not. ``bench`` holds benchmarks for ``scripts/bench.py``; nothing in the library imports it.

May import: numpy, pyarrow, rerun, ``twin.plant``, ``twin.experiments`` (run records) and
``controllers``. Never ``twin.cli`` or ``twin.figures``; ``twin.experiments`` never imports it.
"""

from twin.viz.blueprints import live_blueprint, run_blueprint, series_blueprint
from twin.viz.geometry import (
    CHAMBER_COLORS,
    HIST_CENTRES_DEG,
    HIST_EDGES_DEG,
    RUN_COLORS,
    angle_histogram,
    chamber_points,
    entity_name,
    plate_normals,
    pressure_colors,
    segment_lengths,
)
from twin.viz.live import LivePlantView, LiveRecorder
from twin.viz.record import (
    APP_ID,
    TIME,
    record_identification,
    record_run,
    record_runs,
    record_series,
    set_strict,
)
from twin.viz.screenshot import save_screenshot
from twin.viz.viewer import (
    free_loopback_port,
    resolve_recording,
    view,
    viewer_binary,
    vulkan_available,
    web_viewer_url,
)

__all__ = [
    "APP_ID",
    "CHAMBER_COLORS",
    "HIST_CENTRES_DEG",
    "HIST_EDGES_DEG",
    "RUN_COLORS",
    "TIME",
    "LivePlantView",
    "LiveRecorder",
    "angle_histogram",
    "chamber_points",
    "entity_name",
    "free_loopback_port",
    "live_blueprint",
    "plate_normals",
    "pressure_colors",
    "record_identification",
    "record_run",
    "record_runs",
    "record_series",
    "resolve_recording",
    "run_blueprint",
    "save_screenshot",
    "segment_lengths",
    "series_blueprint",
    "set_strict",
    "view",
    "viewer_binary",
    "vulkan_available",
    "web_viewer_url",
]
