// The COM task's PD on one axis (tasks.ComTask): kd (ċ* − ċ) + kp (c* − c) + (c̈* − c̈), c̈ the COM's drift,
// evaluated as the Python floats it replaced did; ComPD (rows.cpp) and BalanceTarget (balance.cpp) use it.

#pragma once

namespace dynamimic {

inline double com_pd(double kp, double kd, double c_ref, double cd_ref, double cdd_ref, double c, double cd, double cdd) {
    return kd * (cd_ref - cd) + kp * (c_ref - c) + (cdd_ref - cdd);
}

}  // namespace dynamimic
