"""pinadapt: model-based and adaptive control of manipulators on Pinocchio (Lee & Chung 1982 and beyond)."""
