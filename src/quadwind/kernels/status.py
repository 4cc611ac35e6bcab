"""Outcome codes of a flight, shared by the loop (which sets them) and the friendly layer."""

STATUS_OK = 0
STATUS_NONFINITE = 1
STATUS_POSITION = 2
STATUS_RATE = 3
STATUS_ESTIMATOR = 4
STATUS_LAW = 5
STATUS_LAW_NONFINITE = 6
STATUS_REASONS = {
    STATUS_OK: "ok",
    STATUS_NONFINITE: "state became non-finite",
    STATUS_POSITION: "position error exceeded simulation.max_position_error",
    STATUS_RATE: "body rate exceeded simulation.max_body_rate",
    STATUS_ESTIMATOR: "the state estimator diverged (estimator.kind)",
    STATUS_LAW: "the controller's law raised an exception",
    STATUS_LAW_NONFINITE: "the controller's law returned a non-finite command",
}
