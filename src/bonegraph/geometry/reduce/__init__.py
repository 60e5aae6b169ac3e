"""geometry.reduce — the reduction: rigid transforms, paired-point fit (SVD), ICP."""
