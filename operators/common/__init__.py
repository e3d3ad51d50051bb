"""What the operators share besides messages: the pinhole camera model (:mod:`.camera`),
quaternions and angles (:mod:`.geometry`), relevance (:mod:`.relevance`), image resizing
(:mod:`.images`), where the shared data is (:mod:`.data`) and the
headless, offline environment of the tools (:mod:`.headless`)."""
