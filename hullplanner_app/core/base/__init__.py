"""The ground every stage stands on: the errors a user reads (InputError, Cancelled), atomic
writes, the point cloud and triangle mesh types, geodesy, and the measures of a triangle mesh
(ray casting, sampling, topology, error against a truth, where faces came from).
Imports nothing else of the app."""
