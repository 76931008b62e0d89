"""C99 code generated from the design artifacts; stage "codegen"."""
