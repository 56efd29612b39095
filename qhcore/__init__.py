"""qhcore: the pure numpy/scipy core of qh-sandbox (Nie & Necsulescu's quasi-harmonic fields)."""
