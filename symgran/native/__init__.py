"""symgran's own C, and the texts of the libraries built from it (``sources``).

``dense_lu.c`` and ``material_point.c`` are the fused implicit step, ``casadi_external.c`` the
generated kernels in CasADi's external C API, ``shortest_decimal.c`` the CSV formatter.  The
package build (``setup.py``) compiles them at install; ``runtime`` loads what it built.
"""
