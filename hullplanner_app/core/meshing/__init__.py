"""Step 4: a closed mesh from the labelled points, component by component (screened Poisson,
caps, welds, repair, simplification to a budget), and the job the GUI and CLI run.
Imports the stages below it."""
