"""The paper's experiments: Why-VFI moving plane, the simulation study, the surgeon experiment."""
