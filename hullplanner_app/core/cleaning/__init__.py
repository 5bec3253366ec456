"""Step 2 and 3 of the job: removing the noise from the kept points (filters, crops, auto clean)
and labelling the points by component (hull, rudder, shaft, propeller; auto partition).
Imports the stages below it (base, io, survey, document)."""
