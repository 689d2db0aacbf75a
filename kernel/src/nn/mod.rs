//! Neural networks over one preallocated arena: layers, MLPs, ensembles, Adam, losses.
