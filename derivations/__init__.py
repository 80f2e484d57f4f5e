"""The project's models, one derivation file each; ``symgran generate`` writes their code to generated/.

``DEFAULT_MODEL`` is the one a load path or a command runs when it names none: the model of
the paper whose examples the project reproduces.  The toolkit reads it from here, so that no
code outside derivations/ names a particular model.
"""

DEFAULT_MODEL = "granular"
