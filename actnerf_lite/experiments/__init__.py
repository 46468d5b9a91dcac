"""The paper's experiments (section V): Tables I-III, the budget rows, the grasp success rate
(Fig. 7), sweeps of runs (serial or on Ray) and the paper's own numbers to compare with."""
