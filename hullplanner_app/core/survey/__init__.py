"""Where the points come from: the survey (sonar frames, poses, intensity), the survey simulator
over any mesh and the parametric and CAD-like sterns, reading ROS recordings, aligning
navigation, and the site (georeference, water surface, seafloor). Imports core.base and core.io."""
