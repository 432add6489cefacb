; Fault: the goal names the object 'can9', which the problem does not declare.
(define (problem unknown-goal-object)
  (:domain rlgp-mobile-manipulation)
  (:objects box1 box2 - movable table1 - table tray_red - tray)
  (:init (handempty) (on box1 table1) (on box2 table1))
  (:goal (and (on box1 tray_red)
              (on can9 tray_red))))
