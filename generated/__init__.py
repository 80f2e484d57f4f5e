"""Generated model code.  Written by `symgran generate`; do not edit by hand."""
