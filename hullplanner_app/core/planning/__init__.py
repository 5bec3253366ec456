"""Step 6: the inspection plan: the sonar view model, the roadmap of feasible stations, the
selection rules (coverage, uncertainty, random, cost-aware), the TSP and the collision-free
tour, waypoint edits and the evaluation of the rules. The top stage: imports every stage below it."""
