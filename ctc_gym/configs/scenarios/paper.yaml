# The paper's Fig. 3 task: unbounded force, nominal plant.
{}
