"""``lff-param`` (:mod:`~lff_bringup.params.cli`), the parameter client it and the recorder use
(:mod:`~lff_bringup.params.client`), and the generator of the README's parameter tables
(:mod:`~lff_bringup.params.docs`)."""
