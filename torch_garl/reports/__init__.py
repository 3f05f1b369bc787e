"""Testing and drawing a policy: the test of protocol §7 (``evaluate``), its diagnostics
(``scoring``), every figure (``render``) and the capacity test of a state mapper (``capacity``)."""
