"""The science and the data. Never imports Qt, pyvistaqt or hullplanner_app.ui."""
