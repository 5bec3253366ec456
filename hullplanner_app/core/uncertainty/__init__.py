"""Step 5: the Gaussian-process implicit surface's variance on the mesh (exact, fast and
local predictions), the weights of sparse data against complex shape. Imports the stages below it."""
