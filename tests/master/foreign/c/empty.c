/* The shared library of the refusal FMUs (F3Array, F3Clock): only their model description
 * matters, but an FMU holds a real library for its platform. */
int foreign_refusal_placeholder(void) { return 0; }
