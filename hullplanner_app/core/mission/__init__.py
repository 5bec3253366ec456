"""The mission the vehicle flies: stations, legs and route, its exports (HAUV JSON, CSV, QGC
WPL and .plan) and the HTML report. Imports the stages below it, never planning."""
