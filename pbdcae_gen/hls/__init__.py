"""Hardware generation: the plan (numbers), rendering (C++ text via templates), C-sim driver, test vectors, report."""
