"""Tree kernels, written for one trial: the paper's bidirectional RRT (:mod:`.rrt`),
RRT-Connect (:mod:`.connect`), the replanning RRTs' tree surgery (:mod:`.treeops`: invalidate,
prune, reroot) and MP-RRT's forest of cut-off subtrees (:mod:`.forest`)."""
