/*
 * The body's longitudinal dynamics, generated to C by casadi from the config's plant
 * (codegen/virtual_robot.py writes vrobot_plant.c into the build directory):
 *   vrobot_plant_rhs        (x[2], u, t) -> x' = f(x, u, t), x = [position, velocity], u the force
 *   vrobot_plant_input_gain (x[2], u, t) -> df/du at (x, u, t)
 * each with casadi's calling convention and its _work function giving the sizes of the work arrays.
 */
#ifndef VROBOT_PLANT_H
#define VROBOT_PLANT_H

typedef double casadi_real;
typedef long long int casadi_int;

int vrobot_plant_rhs(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
int vrobot_plant_rhs_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int vrobot_plant_input_gain(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
int vrobot_plant_input_gain_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);

#endif /* VROBOT_PLANT_H */
