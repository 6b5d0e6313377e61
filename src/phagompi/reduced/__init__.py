"""The reduced (sharp-interface) model of section 5 and appendix B of the paper: one equation
for the cell's interface r = R(theta, t) of an axisymmetric cell touching a spherical bead."""
