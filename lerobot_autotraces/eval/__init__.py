"""Open-loop evaluation of AutoTraces and LeRobot's other policies on converted test data."""
