"""The board's predictive pressure regulator (the mirror of firmware/softtwin_rig/regulator.cpp):
it lives in :mod:`twin.physics.board_regulator`, so that the twin can actuate as the board does;
re-exported here for the board's Python side."""

from twin.physics.board_regulator import (  # noqa: F401 (re-exports)
    DIFF_MAX,
    EXHAUST,
    HOLD,
    INFLATE,
    TAU_MAX_US,
    U32,
    RegulatorConfig,
    ValveHistory,
    improves,
    note_switch,
    predict_dapa,
    regulate_chamber,
    valve_delta_dapa,
)
