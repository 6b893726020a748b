// Bounded quadratic programs, min 1/2 w'Hw - b'w over 0 <= w <= 1, for the rig's per-frame
// solve: K is small (52 for ARKit), H symmetric positive definite.
#pragma once

#include <Eigen/Core>

namespace codetalker::rig {

struct BoxQpOptions {
  int max_iterations = 100;
  double tolerance = 1e-7;  // stop when no coordinate moves more than this
};

// Projected Newton (Bertsekas 1982): the variables at a bound whose gradient pushes outwards
// are held; a Newton step on the others, projected on the box, with an Armijo backtrack.
// `w` is the warm start on entry and the solution on return; returns the steps taken.
int solve_box_qp(const Eigen::MatrixXd& H, const Eigen::VectorXd& b, Eigen::VectorXd& w,
                 const BoxQpOptions& options = {});

}  // namespace codetalker::rig
