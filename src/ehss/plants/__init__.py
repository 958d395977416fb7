"""Plant models beyond the paper's (docs/plants.md).

``valve_cylinder``: the model of a real axis (single- or double-rod cylinder with two
chamber pressures, a datasheet valve with spool dynamics, friction, end stops, entrained
air), its derived quantities (``ehss plant``) and its reduction to the paper's design model.
"""
