"""The transmission description and its equations: types, validation, kinematics, assembly (eqs. 13-29), the LTV system."""
