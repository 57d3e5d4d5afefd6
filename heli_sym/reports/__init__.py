"""Reports for a reviewer: the stability report of ``analyze``, the paper reproduction, and the
figure helper they (and the sweep report) share."""
